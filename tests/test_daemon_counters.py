"""The daemon's counters are one typed structure; the pipeline's outcomes name its fields (a name that is no field
raises, which the HIL tests would see as a handler error)."""

import pytest

from onboard.daemon.counters import DaemonCounters


def test_a_counter_is_counted_by_its_name_and_an_unknown_name_is_refused():
    counters = DaemonCounters()
    counters.add("nav_gated")
    counters.add("owtt_refused", 2)
    counters.ranges_out += 1
    assert counters.as_dict()["nav_gated"] == 1 and counters.owtt_refused == 2 and counters.ranges_out == 1
    with pytest.raises(KeyError, match="no daemon counter 'nav_gatd'"):
        counters.add("nav_gatd")
    assert sum(counters.as_dict().values()) == 4

