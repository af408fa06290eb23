"""The public face of the C++/Eigen core (`telehaptic._core`).

Import from here, not from `_core`: this module is the small public API over the private core.
"""

from telehaptic._core import (
    HuntCrossleyEstimator,
    MultiFingerEstimator,
    motion_mapping_gain,
)

__all__ = ["HuntCrossleyEstimator", "MultiFingerEstimator", "motion_mapping_gain"]
