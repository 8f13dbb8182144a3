"""Choosing a drive profile: the scenario's ``[drive]`` table checked, and the controller link each profile gets."""

from __future__ import annotations

import pytest

from hil.nodes.drives.cia402 import CiA402Link
from hil.nodes.drives.flexlink import FlexlinkLink
from hil.nodes.drives.odrive import ODriveLink
from hil.nodes.drives.profile import DriveSettings, controller_link, drive_settings
from hil.rig.scenario import scenario_from_dict


@pytest.mark.parametrize("table, field", [({"profile": "canopen"}, "drive.profile"),
                                          ({"profile": "odrive", "node_id": 64}, "drive.node_id"),
                                          ({"profile": "flexlink", "node_id": 1}, "drive.node_id"),
                                          ({"profile": "odrive", "fault_at_s": -1}, "drive.fault_at_s"),
                                          ({"profile": "odrive", "speed": 1}, "unknown key"),
                                          ({"profile": "cia402", "node_id": 0}, "drive.node_id"),
                                          ({"profile": "cia402", "node_id": 128}, "drive.node_id"),
                                          ({"profile": "cia402", "fault_at_s": 0}, "drive.fault_at_s")])
def test_bad_drive_tables_are_refused(table, field) -> None:
    with pytest.raises(ValueError, match=field):
        scenario_from_dict({"name": "x", "drive": table})


def test_default_cia402_node_id_is_one() -> None:
    assert scenario_from_dict({"name": "x", "drive": {"profile": "cia402"}}).drive.node_id == 1


@pytest.mark.parametrize("table, link_type", [({}, FlexlinkLink), ({"profile": "odrive"}, ODriveLink),
                                              ({"profile": "cia402"}, CiA402Link)])
def test_every_profile_has_its_controller_link(table, link_type) -> None:
    settings = drive_settings(table)
    link = controller_link(settings, 4096, 0.008, 2.0)
    assert type(link) is link_type and link.profile == settings.profile
    assert settings == DriveSettings(settings.profile, settings.node_id)
