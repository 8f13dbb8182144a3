"""The bus contract: the DBC (``flexlink.dbc``), its codec, E2E protection, transports, send-path faults.

Imports no other room of ``hil``. Public to the other rooms: ``protocol`` (Encoder, Decoder,
frame ids, counters), ``contract`` (enums made from the DBC's value tables), ``e2e``,
``fault_injection`` (SendPath) and ``transport`` (``open_bus``, the UDS broker).
"""

__all__ = ["contract", "e2e", "fault_injection", "protocol", "transport"]
