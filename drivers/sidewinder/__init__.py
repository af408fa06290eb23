"""Microsoft SideWinder Force Feedback 2 (and any HID PID joystick) over raw HID.

    from telehaptic.drivers import sidewinder
    with sidewinder.open("hid://045e:001b") as stick:   # "sim://" for the emulator
        stick.set_spring_walls(sidewinder.Condition(...), sidewinder.Condition(...))
        print(stick.read_state())

`PidReports` is the descriptor-driven PID codec, `Joystick` the client (effect engine,
guidance walls, typed input), `SidewinderEmulator` the emulated device.
"""

from .client import DEFAULT_URL, Effect, EffectUploadError, Joystick, PoolFullError, open
from .effects import (
    Condition,
    ConstantForce,
    EffectDefinition,
    EffectParameters,
    EffectType,
    Envelope,
    ParameterRangeError,
    Periodic,
    Ramp,
    constant_force,
    damper,
    friction,
    inertia,
    periodic,
    spring,
)
from .emulator import EmulatedHand, SidewinderEmulator, StickModel, bundled_descriptor
from .pid import (
    BlockLoad,
    BlockLoadStatus,
    DeviceCommand,
    EffectOperation,
    PidReports,
    Pool,
    UnsupportedDeviceError,
)
from .state import InputDecoder, JoystickState, PidState

__all__ = [
    "DEFAULT_URL",
    "BlockLoad",
    "BlockLoadStatus",
    "Condition",
    "ConstantForce",
    "DeviceCommand",
    "Effect",
    "EffectDefinition",
    "EffectOperation",
    "EffectParameters",
    "EffectType",
    "EffectUploadError",
    "EmulatedHand",
    "Envelope",
    "InputDecoder",
    "Joystick",
    "JoystickState",
    "ParameterRangeError",
    "Periodic",
    "PidReports",
    "PidState",
    "Pool",
    "PoolFullError",
    "Ramp",
    "SidewinderEmulator",
    "StickModel",
    "UnsupportedDeviceError",
    "bundled_descriptor",
    "constant_force",
    "damper",
    "friction",
    "inertia",
    "open",
    "periodic",
    "spring",
]
