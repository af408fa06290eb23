"""Pioneer 3-AT and Pioneer Arm over ARCOS: driver, arm kinematics and a faithful emulator.

    from telehaptic.drivers import arcos
    with arcos.connect("tcp://127.0.0.1:8101") as robot:
        robot.set_velocity(0.2, 0.0)
        print(robot.state.x_m, robot.state.battery_v)
        robot.arm.start()
        robot.arm.set_joint_positions_deg([0, 30, -60, 0, -60])

    emulator = arcos.Emulator()          # in-process robot for tests
    url = emulator.serve_pty()           # or serve_tcp(); a background thread
    ...; emulator.close()
"""

from .arm import (
    CameraStepResult,
    PioneerArm,
    PioneerArmKinematics,
    degrees_to_ticks,
    ticks_to_degrees,
)
from .client import (
    DEFAULT_BAUD_RATES,
    ArcosClient,
    Bumpers,
    ClientOptions,
    RobotIdentity,
    RobotState,
    Stall,
    connect,
)
from .codec import ArmStatus, StatusLayout
from .emulator import Box, Emulator, EmulatorTiming, JointInfo, Scene
from .errors import (
    ArcosAlreadyOpenError,
    ArcosArmError,
    ArcosChecksumStormError,
    ArcosConfigError,
    ArcosConnectError,
    ArcosError,
    ArcosLinkError,
    ArcosLinkLostError,
    ArcosNoArmError,
    ArcosProtocolError,
    ArcosRangeError,
    ArcosSyncError,
)
from .params import ROBOT_PARAMS, RobotParams, params_for

__all__ = [
    "DEFAULT_BAUD_RATES",
    "ROBOT_PARAMS",
    "ArcosAlreadyOpenError",
    "ArcosArmError",
    "ArcosChecksumStormError",
    "ArcosClient",
    "ArcosConfigError",
    "ArcosConnectError",
    "ArcosError",
    "ArcosLinkError",
    "ArcosLinkLostError",
    "ArcosNoArmError",
    "ArcosProtocolError",
    "ArcosRangeError",
    "ArcosSyncError",
    "ArmStatus",
    "Box",
    "Bumpers",
    "CameraStepResult",
    "ClientOptions",
    "Emulator",
    "EmulatorTiming",
    "JointInfo",
    "PioneerArm",
    "PioneerArmKinematics",
    "RobotIdentity",
    "RobotParams",
    "RobotState",
    "Scene",
    "Stall",
    "StatusLayout",
    "connect",
    "degrees_to_ticks",
    "params_for",
    "ticks_to_degrees",
]
