"""The bus contract: the DBC (``flexlink.dbc``), its codec, E2E protection, transports, send-path faults.

Imports no other room of ``hil``. Public to the other rooms: ``protocol`` (Encoder, Decoder,
frame ids, counters), ``contract`` (enums made from the DBC's value tables), ``e2e``,
``fault_injection`` (SendPath), ``transport`` (``open_bus``, the UDS broker), ``secoc`` and
``freshness`` (authenticated frames, the key file; ``docs/security.md``), ``freshness_store`` (the trip
counter in an NVM page: freshness that survives a reset).
"""

__all__ = ["contract", "e2e", "fault_injection", "freshness", "freshness_store", "id_plan", "protocol", "secoc", "transport"]
