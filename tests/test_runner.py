"""lmnav.runner's lane selections (pure host code: no compile) and the shared result base."""

import dataclasses

import numpy as np

from lmnav import runner


def test_bucket_and_compact_width():
    assert [runner.bucket(n, 60) for n in (0, 1, 2, 3, 5, 17, 33, 60)] == [2, 2, 2, 4, 8, 32, 60, 60]
    assert runner.bucket(1, 1) == 1  # a one-lane batch stays at width 1
    assert runner.compact_width(3, 64, multiple=8) == 16 and runner.compact_width(17, 64, multiple=8) == 32  # >= 2 a device
    assert runner.compact_width(9, 12, multiple=8) == 12  # never wider than the batch


def test_compaction_selection():
    done = np.array([True, False, True, True, False, True, True, True])
    idx = runner.compaction(8)(done, 0)
    assert len(idx) == 2 and list(idx) == [1, 4]  # two running lanes: width 2, just them
    done[4] = True
    idx = runner.compaction(8)(done, 3)
    assert len(idx) == 2 and 1 in idx and list(idx) == sorted(idx)  # padded with a finished lane to width 2
    assert list(runner.every_lane(5)(done[:5], 7)) == [0, 1, 2, 3, 4]


def test_replay_follows_the_main_runs_width_schedule():
    sel = runner.replay([8, 4, 2, 1, 1])
    assert [len(sel(None, i)) for i in range(7)] == [2, 2, 2, 1, 1, 1, 1]
    assert [len(runner.replay([4, 2])(None, i)) for i in range(4)] == [2, 2, 2, 2]  # never narrower than 2


def test_study_and_sweep_results_share_the_lane_fields():
    from lmnav.experiment import StudyResult
    from lmnav.sweep import SweepResult

    base = {f.name for f in dataclasses.fields(runner.LaneResult)}
    for cls in (StudyResult, SweepResult):
        assert issubclass(cls, runner.LaneResult) and base <= {f.name for f in dataclasses.fields(cls)}
