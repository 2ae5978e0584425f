"""The soak (tools/soak.py) in miniature, as CI runs it: two 30-fps streams for a few seconds into one daemon.

What is asserted is the frame accounting, not timing: every skeleton sent reached the daemon, each was processed
or counted as overwritten (the latest-value policy), and each processed frame was answered by a JointCommand.
The long run with RSS and latency trends is in docs/RELIABILITY.md.
"""

from __future__ import annotations

import pytest

from tools import soak

pytestmark = pytest.mark.slow  # starts processes (daemon, tools, routers or the simulator)

# Per-binding tables (soak writes one [[bindings]] header per stream): the arm side only, as in test_daemon.
ARM_ONLY = "[bindings.hand]\nenabled = false\n[bindings.gesture]\nenabled = false\n"


def test_short_soak_loses_nothing_beyond_latest_value():
    """Two streams for seconds: nothing lost in transit, every frame processed or counted overwritten, and answered."""
    r = soak.run_soak(streams=2, seconds=6.0, sample_s=2.0, extra_toml=ARM_ONLY, warmup=1.0,
                      log=lambda line: None)
    assert r["lost_in_transit"] == 0, r["per_stream"]
    assert r["unaccounted"] == 0, r["per_stream"]
    assert r["unanswered_processed"] == 0, r["per_stream"]
    assert r["decode_errors"] == 0
    assert r["daemon_exit_code"] == 0
    for stream in r["per_stream"].values():
        assert stream["sent"] > 0 and stream["processed"] > 0
    assert len(r["samples"]) >= 2 and all(s["rss_mb"] > 0 for s in r["samples"])
