"""The drive link's contract: the events a frame can mean, a link's stats, what every link must provide."""

from __future__ import annotations

import can
import pytest

from hil.nodes.drives.base import FRESH, NOTHING, PROFILES, UNTRUSTED, DriveLink, LinkStats
from hil.nodes.drives.odrive import ODriveLink


def test_each_event_says_one_thing() -> None:
    assert (NOTHING.sample, NOTHING.fresh, NOTHING.untrusted) == (None, False, False)
    assert FRESH.fresh and not FRESH.untrusted and UNTRUSTED.untrusted and not UNTRUSTED.fresh


def test_stats_start_at_zero() -> None:
    assert set(vars(LinkStats()).values()) == {0}


def test_a_link_without_its_protocol_cannot_be_built() -> None:
    class Half(DriveLink):
        profile = "half"
        messages = ()

        def owns(self, frame: can.Message) -> bool:
            return False

    with pytest.raises(TypeError, match="abstract"):
        Half()


def test_a_link_needs_no_authenticator_reset_or_periodic_frames_by_default() -> None:
    link = ODriveLink(3, 4096)  # keeps the defaults
    assert link.secured == () and link.on_auth(None, 0.0) == NOTHING
    assert link.reset() is None and link.poll_due_s() is None


def test_every_profile_is_named() -> None:
    assert PROFILES == ("flexlink", "odrive", "cia402")
