"""Pure-simulation guided trial: scene -> tracker -> controller -> simulated operator -> kinematic
gripper camera -> scene, at the camera rate. No drivers: this checks the guidance law's
behaviour in closed loop (the session over the emulators is built elsewhere on the same API).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from telehaptic.guidance.controller import (
    APPROACH_STATES,
    GuidanceController,
    GuidancePipeline,
    TaskState,
)
from telehaptic.guidance.law import AxisWall
from telehaptic.guidance.tracker import ObjectTracker
from telehaptic.sim.operator import SimulatedOperator
from telehaptic.sim.rig import KinematicGripperCamera
from telehaptic.sim.scene import Scene


@dataclass
class TrialSample:
    time_s: float
    state: str
    true_error_px: float  # ground-truth distance of the target's projection from the image centre
    true_depth_m: float
    estimated_depth_m: float | None
    stick_di: tuple[float, float]
    x_wall: AxisWall
    y_wall: AxisWall


@dataclass
class TrialResult:
    centering_completed: bool
    centering_time_s: float  # first time the controller left CENTERING for approaching
    centering_error_px: float  # ground truth at that moment
    final_error_px: float
    approach_completed: bool  # ended in HOLD with the true distance inside the grasp zone
    touched: bool
    final_distance_m: float
    min_distance_m: float
    samples: list[TrialSample] = field(default_factory=list)

    def summary(self) -> dict[str, dict[str, object]]:
        """The shape `telehaptic run --sim --session guidance --json` reports (NaN -> None)."""

        def number(value: float) -> float | None:
            return None if math.isnan(value) else float(value)

        return {
            "centering": {
                "completed": self.centering_completed,
                "time_s": number(self.centering_time_s),
                "final_error_px": number(self.final_error_px),
                "error_at_completion_px": number(self.centering_error_px),
            },
            "approaching": {
                "completed": self.approach_completed,
                "touched": self.touched,
                "final_distance_m": number(self.final_distance_m),
                "min_distance_m": number(self.min_distance_m),
            },
        }


def run_guided_trial(
    scene: Scene,
    tracker: ObjectTracker,
    controller: GuidanceController,
    operator: SimulatedOperator,
    rig: KinematicGripperCamera,
    duration_s: float,
    frame_rate_hz: float = 30.0,
    substeps: int = 6,
    touch_distance_m: float = 0.03,
    arm_feedback: bool = True,
) -> TrialResult:
    """Run one guided trial for `duration_s` of simulated time.

    With `arm_feedback` the controller is told where the arm actually is (in stick units); without
    it, it assumes the arm is where the stick points, as a system with open-loop servos must.
    """
    pipeline = GuidancePipeline(tracker, controller)
    zones = controller.config.zones
    cx, cy = scene.intrinsics.centre_px
    frame_s = 1.0 / frame_rate_hz
    samples: list[TrialSample] = []
    centering_time = math.nan
    centering_error = math.nan
    min_distance = math.inf
    touched = False
    frames = round(duration_s * frame_rate_hz)
    for i in range(frames):
        t = i * frame_s
        pose = rig.pose()
        truth = scene.truth(pose)
        arm = rig.stick_equivalent_di() if arm_feedback else None
        out = pipeline.process(scene.render(pose), tuple(operator.position_di), arm)
        true_error = math.hypot(truth.centre_px[0] - cx, truth.centre_px[1] - cy)
        if out.state in APPROACH_STATES and math.isnan(centering_time):
            centering_time = t
            centering_error = true_error
        rig.set_mode(out.state in APPROACH_STATES, tuple(operator.position_di))
        samples.append(
            TrialSample(
                t,
                out.state.value,
                true_error,
                truth.depth_m,
                out.distance_m,
                (float(operator.position_di[0]), float(operator.position_di[1])),
                out.x_wall,
                out.y_wall,
            )
        )
        for _ in range(substeps):
            operator.step(out.walls, frame_s / substeps)
            rig.step(frame_s / substeps, tuple(operator.position_di))
            depth = scene.truth(rig.pose()).depth_m
            min_distance = min(min_distance, depth)
            touched = touched or depth < touch_distance_m
    final_truth = scene.truth(rig.pose())
    final_error = math.hypot(final_truth.centre_px[0] - cx, final_truth.centre_px[1] - cy)
    final_state = samples[-1].state if samples else TaskState.IDLE.value
    in_zone = zones.grasp_near_m <= final_truth.depth_m <= zones.grasp_far_m
    return TrialResult(
        centering_completed=not math.isnan(centering_time),
        centering_time_s=centering_time,
        centering_error_px=centering_error,
        final_error_px=final_error,
        approach_completed=final_state == TaskState.HOLD.value and in_zone,
        touched=touched,
        final_distance_m=final_truth.depth_m,
        min_distance_m=min_distance,
        samples=samples,
    )
