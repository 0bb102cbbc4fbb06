"""A recorder arm: stands in for franky at the one call that moves the robot."""

from __future__ import annotations

import pytest

from simpact.core.types import Pose
from simpact.robot.safety import Segment

DOWN = (0.0, 1.0, 0.0, 0.0)  # TCP z pointing down the world z axis


class RecorderArm:
    """Records every segment that reaches ``move`` and jumps to its target; ``fail_at`` raises on that move,
    ``reflex_at`` reports a robot error after it, ``miss_m`` stops that far short in x."""

    def __init__(
        self,
        start: Pose,
        width: float = 0.08,
        fail_at: int | None = None,
        reflex_at: int | None = None,
        miss_m: float = 0.0,
        interrupt_at: int | None = None,
    ):
        self.pose, self.w = start, width
        self.moves: list[Segment] = []
        self.stops = 0
        self.fail_at, self.reflex_at, self.miss_m, self.interrupt_at = fail_at, reflex_at, miss_m, interrupt_at
        self._error = False

    def tcp_pose(self) -> Pose:
        return self.pose

    def width(self) -> float:
        return self.w

    def move(self, seg: Segment) -> None:
        assert isinstance(seg, Segment)
        n = len(self.moves)
        self.moves.append(seg)
        if n == self.fail_at:
            raise RuntimeError("libfranka: cartesian_reflex")
        if n == self.interrupt_at:
            raise KeyboardInterrupt
        p = list(seg.target.position)
        p[0] -= self.miss_m
        self.pose = Pose(position=tuple(p), quat_wxyz=seg.target.quat_wxyz)
        self.w = seg.width_m
        self._error = n == self.reflex_at

    def has_errors(self) -> bool:
        return self._error

    def stop(self) -> None:
        self.stops += 1


@pytest.fixture
def start_pose() -> Pose:
    return Pose(position=(0.45, 0.0, 0.3), quat_wxyz=DOWN)
