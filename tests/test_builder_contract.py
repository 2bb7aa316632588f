"""The written Builder protocol (builders/contract.py): both builders implement its steps with its signatures, and
BuildSummary prints every build the same way."""

import inspect
from pathlib import Path

import pytest

from nightbench.builders.contract import Builder, BuildSummary, plural
from nightbench.builders.nuscenes import NuScenesBuilder
from nightbench.builders.robotcar import RobotCarBuilder

STEPS = ("plan", "start", "finish", "summarize")


@pytest.mark.parametrize("cls", [RobotCarBuilder, NuScenesBuilder])
def test_both_builders_implement_the_protocol(cls):
    for step in STEPS:
        want = list(inspect.signature(getattr(Builder, step)).parameters)
        assert list(inspect.signature(getattr(cls, step)).parameters) == want, step
    assert len(inspect.signature(cls.work).parameters) == 2 and cls.work.__qualname__ == "_frame_work"  # work(context,
    # job): a module-level function, so that it pickles by reference to any worker


def _summary(**kw) -> BuildSummary:
    base = dict(out=Path("/data/rc"), name="rc-night", layout="nightbench", source="sequence S", train_frames=5,
                test_frames=2, manifest_hash="0123456789abcdef", record={}, train_groups="1 segment",
                test_notes=("0 candidates rejected by GT checks",), details=("selection: x",))
    return BuildSummary(**{**base, **kw})


def test_summary_lines_for_a_full_a_test_only_and_a_finished_build():
    assert _summary().lines() == [
        "/data/rc: rc-night (nightbench layout), sequence S: 5 training frames in 1 segment, 2 test frames (0 "
        "candidates rejected by GT checks); manifest 0123456789ab", "selection: x"]
    assert _summary(training_part=False, sizes="test images and GT 8x4").lines()[0] == (
        "/data/rc: rc-night (nightbench layout), sequence S, test frames only: 2 test frames (0 candidates rejected "
        "by GT checks); test images and GT 8x4; no training part; manifest 0123456789ab")
    assert _summary(already_complete=True).lines() == [
        "/data/rc: already complete (rc-night, manifest 0123456789ab): this build finished with the same parameters "
        "and inputs; nothing to do"]
    assert _summary().warnings() == []
    assert _summary(skipped={"7": "bad"}, skipped_file="skipped_frames_night.csv").warnings() == [
        "skipped 1 bad frame(s), listed in skipped_frames_night.csv"]
    assert (plural(1, "segment"), plural(0, "training scene")) == ("1 segment", "0 training scenes")
