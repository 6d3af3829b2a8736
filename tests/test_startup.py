"""Start-up stretches with the collector paused (insgnss_cli/startup.py): once per process each."""

from __future__ import annotations

import gc

from insgnss_cli.startup import quiet_gc


def test_a_quiet_stretch_freezes_what_it_made_once_and_restores_the_collector():
    assert gc.isenabled()
    frozen = gc.get_freeze_count()
    with quiet_gc("test stretch"):
        assert not gc.isenabled()
        made = [[i] for i in range(1000)]  # containers the collector tracks
    assert gc.isenabled() and gc.get_freeze_count() >= frozen + len(made)
    frozen = gc.get_freeze_count()
    with quiet_gc("test stretch"):  # the same stretch again (a second run in this process): as it is
        assert gc.isenabled()
        garbage = [[i] for i in range(1000)]
    assert gc.get_freeze_count() == frozen, "a second pause froze what the first run left"
    del made, garbage


def test_a_nested_stretch_keeps_the_outer_pause():
    with quiet_gc("test outer"):
        with quiet_gc("test inner"):
            assert not gc.isenabled()
        assert not gc.isenabled()
    assert gc.isenabled()
