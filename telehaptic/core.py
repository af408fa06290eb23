"""The public face of the C++/Eigen core (`telehaptic._core`).

Import from here, not from `_core`: this module is the small public API over the private core.
"""

from telehaptic._core import (
    FalconFrameParser,
    FalconKinematics,
    FalconLoop,
    FalconMotorCommand,
    FalconRecordingHook,
    ForceLawConfig,
    ForceLawKind,
    HuntCrossleyEstimator,
    MultiFingerEstimator,
    RtLoop,
    SafetyEnvelope,
    SimFalcon,
    SimFalconPtyServer,
    decode_falcon_device_frame,
    decode_falcon_host_frame,
    encode_falcon_device_frame,
    encode_falcon_host_frame,
    evaluate_force_law,
    measure_sleep_floor,
    motion_mapping_gain,
)

__all__ = ["HuntCrossleyEstimator", "MultiFingerEstimator", "motion_mapping_gain"]
__all__ += [
    "FalconFrameParser",
    "FalconKinematics",
    "FalconLoop",
    "FalconMotorCommand",
    "FalconRecordingHook",
    "ForceLawConfig",
    "ForceLawKind",
    "RtLoop",
    "SafetyEnvelope",
    "SimFalcon",
    "SimFalconPtyServer",
    "decode_falcon_device_frame",
    "decode_falcon_host_frame",
    "encode_falcon_device_frame",
    "encode_falcon_host_frame",
    "evaluate_force_law",
    "measure_sleep_floor",
]
