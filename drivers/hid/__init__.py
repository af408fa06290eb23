"""Reusable HID layer: report descriptor parser, report layouts, HID transports.

HID devices talk in whole reports, not byte streams, so they do not use `drivers.transport`.
"""

from .descriptor import (
    DescriptorError,
    Field,
    RawBits,
    ReportDescriptor,
    ReportError,
    ReportLayout,
    Slot,
)

__all__ = [
    "DescriptorError",
    "Field",
    "RawBits",
    "ReportDescriptor",
    "ReportError",
    "ReportLayout",
    "Slot",
]
