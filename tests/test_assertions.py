"""assertions.py: assert_safe, assert_no_contacts and friends, and what their messages name."""

from __future__ import annotations

import pytest

import ftcbf_mj as fm
from scene_texts import UNSAFE_SCENE


def test_assertion_messages_name_pair_time_and_margin():
    res = fm.run(UNSAFE_SCENE, recording=False)
    with pytest.raises(AssertionError) as exc:
        fm.assert_safe(res, margin=0.05)
    msg = str(exc.value)
    assert "agent_0 and agent_1" in msg and "at t = " in msg and "margin 0.05 m" in msg and "short by" in msg
    with pytest.raises(AssertionError, match="agent_0 and agent_1 bodies overlap"):
        fm.assert_no_contacts(res)
    fm.assert_safe(res, covered_only=True)  # the theory owes nothing to two blind agents
