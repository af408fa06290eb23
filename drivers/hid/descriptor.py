"""HID report descriptor parser and the report layouts it yields (HID 1.11, section 6.2.2).

`ReportDescriptor.parse(data)` walks the short items keeping the global state (with push/pop),
the local state (usages, usage ranges) and the collection stack, and turns every Input, Output
and Feature main item into a `Field`: where its bits sit in the report, how many elements it
has, which usages they carry, and their logical/physical ranges and units. Fields are grouped
per (kind, report ID) into `ReportLayout`s, which pack and unpack whole reports.

Bit offsets in this module count from the first bit of the report as it travels on the wire,
report ID byte included (the ID occupies bits 0..7 when the device numbers its reports), so a
field's value is `(int.from_bytes(report, "little") >> bit_offset) & mask`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from .usages import usage_name

__all__ = [
    "DescriptorError",
    "Field",
    "RawBits",
    "ReportDescriptor",
    "ReportError",
    "ReportLayout",
    "Slot",
]

KINDS = ("input", "output", "feature")
_MAIN_KIND = {0x8: "input", 0x9: "output", 0xB: "feature"}
# Limits that keep a hostile descriptor from making us allocate without bound (the kernel has
# similar ones: HID_MAX_USAGES, HID_MAX_BUFFER_SIZE).
MAX_USAGES_PER_ITEM = 12288
MAX_REPORT_COUNT = 12288
MAX_REPORT_SIZE_BITS = 256  # as the kernel allows
MAX_REPORT_BYTES = 16384
MAX_COLLECTION_DEPTH = 64
MAX_PUSH_DEPTH = 16

# Main item data bits.
FLAG_CONSTANT = 0x01
FLAG_VARIABLE = 0x02
FLAG_RELATIVE = 0x04
FLAG_NULL_STATE = 0x40
FLAG_BUFFERED_BYTES = 0x100


class DescriptorError(ValueError):
    """The report descriptor is malformed; the message gives the byte offset and the item."""


class ReportError(ValueError):
    """A report does not fit its layout: wrong length, wrong ID, value out of range."""


@dataclass(frozen=True)
class Field:
    """One Input/Output/Feature main item: `count` elements of `bit_size` bits each."""

    kind: str
    report_id: int
    bit_offset: int  # of element 0, from the start of the report including the ID byte
    bit_size: int
    count: int
    flags: int
    usages: tuple[int, ...]  # variable: one per element; array: the selectable usages
    logical_min: int
    logical_max: int
    physical_min: int
    physical_max: int
    unit: int
    unit_exponent: int
    collections: tuple[int, ...]  # usages of the enclosing collections, outermost first

    @property
    def is_constant(self) -> bool:
        return bool(self.flags & FLAG_CONSTANT)

    @property
    def is_variable(self) -> bool:
        return bool(self.flags & FLAG_VARIABLE)

    @property
    def is_array(self) -> bool:
        return not self.flags & FLAG_VARIABLE

    @property
    def has_null_state(self) -> bool:
        return bool(self.flags & FLAG_NULL_STATE)

    @property
    def signed(self) -> bool:
        return self.logical_min < 0

    def describe(self) -> str:
        names = ", ".join(usage_name(u) for u in self.usages[:4]) or "padding"
        if len(self.usages) > 4:
            names += ", ..."
        return (
            f"{self.kind} report {self.report_id} field [{names}] at bit {self.bit_offset}, "
            f"{self.count} x {self.bit_size} bits, logical {self.logical_min}..{self.logical_max}"
        )


@dataclass(frozen=True)
class Slot:
    """One element of one field: the unit that pack/unpack deal in.

    For a variable field the slot's `usage` is the element's usage and the value is the datum.
    For an array field (a selector such as Effect Type) `usage` is the field's first usage,
    `choices` lists the selectable usages and the value is `logical_min + index`.
    """

    field: Field
    index: int
    usage: int

    @property
    def bit_offset(self) -> int:
        return self.field.bit_offset + self.index * self.field.bit_size

    @property
    def name(self) -> str:
        return usage_name(self.usage)

    @property
    def mask(self) -> int:
        return (1 << self.field.bit_size) - 1

    def encode(self, value: int) -> int:
        """The slot's bits for a logical `value`, shifted into place; range-checked."""
        f = self.field
        if isinstance(value, RawBits):
            if not 0 <= value <= self.mask:
                raise ReportError(
                    f"{self.name}: raw value {int(value)} does not fit in {f.bit_size} bits"
                )
            return int(value) << self.bit_offset
        if not f.logical_min <= value <= f.logical_max:
            raise ReportError(
                f"{self.name}: value {value} outside the logical range "
                f"{f.logical_min}..{f.logical_max} of {f.kind} report {f.report_id}"
            )
        return (value & self.mask) << self.bit_offset

    def decode(self, report_bits: int) -> int:
        """The slot's logical value (sign-extended when the logical range is signed)."""
        raw = (report_bits >> self.bit_offset) & self.mask
        if self.field.signed and raw >> (self.field.bit_size - 1):
            raw -= 1 << self.field.bit_size
        return raw

    def selector_value(self, selected_usage: int) -> int:
        """For an array slot: the value that selects `selected_usage`."""
        try:
            index = self.field.usages.index(selected_usage)
        except ValueError:
            raise ReportError(
                f"{usage_name(selected_usage)} is not one of the choices of {self.field.describe()}"
            ) from None
        return self.field.logical_min + index

    def selected_usage(self, value: int) -> int | None:
        """For an array slot: the usage a decoded value selects, None for no selection."""
        index = value - self.field.logical_min
        if 0 <= index < len(self.field.usages) and value <= self.field.logical_max:
            return self.field.usages[index]
        return None


class RawBits(int):
    """A value written as raw bits, outside the logical range (e.g. 0xFFFF = infinite duration)."""


@dataclass
class ReportLayout:
    """Every field of one report (kind, report ID) in bit order."""

    kind: str
    report_id: int
    fields: list[Field] = field(default_factory=list)
    size_bits: int = 0  # payload bits, without the ID byte

    @property
    def size_bytes(self) -> int:
        """Bytes on the wire, the report ID byte included when the device numbers reports."""
        return (self.size_bits + 7) // 8 + (1 if self.report_id else 0)

    @property
    def collections(self) -> set[int]:
        return {u for f in self.fields for u in f.collections}

    def slot(self, usage: int, *, within: int | None = None) -> Slot:
        """The slot carrying `usage` (for arrays: the field offering it as a choice).

        `within` restricts the search to fields inside a collection with that usage, for
        reports where the same usage appears twice.
        """
        for f in self.fields:
            if within is not None and within not in f.collections:
                continue
            if usage in f.usages:
                if f.is_array:
                    return Slot(f, 0, f.usages[0])
                return Slot(f, f.usages.index(usage), usage)
        # A selector array is also found by the usage of its logical collection
        # (e.g. the Effect Type collection around the ET ... usages).
        for f in self.fields:
            if (
                f.is_array and f.usages and f.collections and f.collections[-1] == usage
                and (within is None or within in f.collections)
            ):
                return Slot(f, 0, f.usages[0])
        where = f" inside {usage_name(within)}" if within is not None else ""
        raise KeyError(
            f"{self.kind} report {self.report_id} has no field for {usage_name(usage)}{where}"
        )

    def has(self, usage: int) -> bool:
        return any(usage in f.usages for f in self.fields)

    def slots(self) -> Iterable[Slot]:
        for f in self.fields:
            if f.is_constant:
                continue
            if f.is_array:
                for i in range(f.count):
                    yield Slot(f, i, f.usages[0] if f.usages else 0)
            else:
                for i, u in enumerate(f.usages[: f.count]):
                    yield Slot(f, i, u)

    def pack(self, values: Mapping[Slot, int]) -> bytes:
        """The report bytes (ID first) with every given slot set; all other bits zero."""
        bits = self.report_id
        for slot, value in values.items():
            bits |= slot.encode(value)
        return bits.to_bytes(self.size_bytes, "little")

    def check(self, data: bytes) -> int:
        """Validate length and ID of a received report; return it as one little-endian int."""
        if len(data) < self.size_bytes:
            raise ReportError(
                f"{self.kind} report {self.report_id} truncated: {len(data)} bytes, "
                f"expected {self.size_bytes}"
            )
        if self.report_id and data[0] != self.report_id:
            raise ReportError(
                f"expected {self.kind} report {self.report_id}, got report ID {data[0]}"
            )
        return int.from_bytes(data[: self.size_bytes], "little")

    def unpack(self, data: bytes) -> dict[int, int]:
        """Every variable element by usage; array selections as {selected usage: 1}."""
        bits = self.check(data)
        values: dict[int, int] = {}
        for slot in self.slots():
            value = slot.decode(bits)
            if slot.field.is_array:
                if len(slot.field.usages) == 1:
                    values[slot.usage] = value  # a single-usage "array" carries a plain value
                else:
                    chosen = slot.selected_usage(value)
                    if chosen is not None:
                        values[chosen] = 1
            else:
                values[slot.usage] = value
        return values


@dataclass
class _Globals:
    usage_page: int = 0
    logical_min: int = 0
    logical_max: int = 0
    physical_min: int = 0
    physical_max: int = 0
    unit_exponent: int = 0
    unit: int = 0
    report_size: int = 0
    report_id: int = 0
    report_count: int = 0
    logical_max_size: int = 4  # data bytes of the Logical Maximum item, for its sign
    physical_max_size: int = 4

    def copy(self) -> _Globals:
        return _Globals(**self.__dict__)


def _signed(value: int, size: int) -> int:
    bits = size * 8
    if size and value >> (bits - 1):
        return value - (1 << bits)
    return value


class ReportDescriptor:
    """A parsed report descriptor: the layouts of every report, by kind and ID."""

    def __init__(self, raw: bytes, reports: dict[tuple[str, int], ReportLayout]) -> None:
        self.raw = raw
        self.reports = reports

    @property
    def numbered(self) -> bool:
        """True when the device prefixes reports with a report ID byte."""
        return any(rid for _, rid in self.reports)

    def layout(self, kind: str, report_id: int) -> ReportLayout:
        if kind not in KINDS:
            raise ValueError(f"report kind must be one of {KINDS}, got {kind!r}")
        try:
            return self.reports[(kind, report_id)]
        except KeyError:
            known = sorted(rid for k, rid in self.reports if k == kind)
            raise KeyError(
                f"descriptor has no {kind} report with ID {report_id} (it has {known})"
            ) from None

    def report_size(self, kind: str, report_id: int) -> int:
        """Size in bytes of the report as sent, including the report ID byte."""
        return self.layout(kind, report_id).size_bytes

    def find(self, kind: str, collection_usage: int) -> ReportLayout:
        """The report of `kind` whose fields sit inside a collection with this usage."""
        for (k, _), layout in sorted(self.reports.items()):
            if k == kind and collection_usage in layout.collections:
                return layout
        raise KeyError(f"descriptor has no {kind} report for {usage_name(collection_usage)}")

    @classmethod
    def parse(cls, data: bytes) -> ReportDescriptor:
        """Parse a report descriptor; raise DescriptorError naming the offending item."""
        data = bytes(data)
        if not data:
            raise DescriptorError("report descriptor is empty")
        state = _Globals()
        stack: list[_Globals] = []
        local_usages: list[int] = []
        usage_min: int | None = None
        collections: list[int] = []
        bit_cursor: dict[tuple[str, int], int] = {}
        fields: dict[tuple[str, int], list[Field]] = {}
        position = 0
        while position < len(data):
            start = position
            prefix = data[position]
            if prefix == 0xFE:  # long item: skip (none are defined)
                if position + 3 > len(data):
                    raise DescriptorError(f"byte {start}: truncated long item header")
                length = data[position + 1]
                position += 3 + length
                if position > len(data):
                    raise DescriptorError(f"byte {start}: long item runs past the end")
                continue
            size = (0, 1, 2, 4)[prefix & 0x3]
            item_type = (prefix >> 2) & 0x3
            tag = prefix >> 4
            if position + 1 + size > len(data):
                raise DescriptorError(
                    f"byte {start}: item 0x{prefix:02x} needs {size} data bytes, "
                    f"only {len(data) - position - 1} left"
                )
            value = int.from_bytes(data[position + 1 : position + 1 + size], "little")
            position += 1 + size

            if item_type == 0:  # main
                if tag in _MAIN_KIND:
                    kind = _MAIN_KIND[tag]
                    key = (kind, state.report_id)
                    new_field = cls._main_field(
                        start, kind, value, state, local_usages, bit_cursor.get(key, 0),
                        tuple(collections),
                    )
                    if new_field is not None:
                        fields.setdefault(key, []).append(new_field)
                        bit_cursor[key] = bit_cursor.get(key, 0) + (
                            state.report_size * state.report_count
                        )
                        if bit_cursor[key] > MAX_REPORT_BYTES * 8:
                            raise DescriptorError(
                                f"byte {start}: {kind} report {state.report_id} exceeds "
                                f"{MAX_REPORT_BYTES} bytes"
                            )
                elif tag == 0xA:  # collection
                    if len(collections) >= MAX_COLLECTION_DEPTH:
                        raise DescriptorError(f"byte {start}: collections nested too deep")
                    collections.append(local_usages[0] if local_usages else 0)
                elif tag == 0xC:  # end collection
                    if not collections:
                        raise DescriptorError(f"byte {start}: End Collection without Collection")
                    collections.pop()
                else:
                    raise DescriptorError(f"byte {start}: unknown main item tag 0x{tag:x}")
                local_usages = []
                usage_min = None
            elif item_type == 1:  # global
                if tag == 0x0:
                    state.usage_page = value
                elif tag == 0x1:
                    state.logical_min = _signed(value, size)
                elif tag == 0x2:
                    state.logical_max = value  # sign decided at the main item
                    state.logical_max_size = size
                elif tag == 0x3:
                    state.physical_min = _signed(value, size)
                elif tag == 0x4:
                    state.physical_max = value
                    state.physical_max_size = size
                elif tag == 0x5:
                    # The spec says a 4-bit signed nibble; many descriptors write a signed byte.
                    state.unit_exponent = _signed(value, 1) if value > 0xF else (
                        value - 16 if value & 0x8 else value
                    )
                elif tag == 0x6:
                    state.unit = value
                elif tag == 0x7:
                    if not 0 < value <= MAX_REPORT_SIZE_BITS:
                        raise DescriptorError(
                            f"byte {start}: Report Size {value} bits is not "
                            f"1..{MAX_REPORT_SIZE_BITS}"
                        )
                    state.report_size = value
                elif tag == 0x8:
                    if not 0 < value <= 0xFF:
                        raise DescriptorError(f"byte {start}: Report ID {value} is not 1..255")
                    state.report_id = value
                elif tag == 0x9:
                    if value > MAX_REPORT_COUNT:
                        raise DescriptorError(
                            f"byte {start}: Report Count {value} exceeds {MAX_REPORT_COUNT}"
                        )
                    state.report_count = value
                elif tag == 0xA:
                    if len(stack) >= MAX_PUSH_DEPTH:
                        raise DescriptorError(f"byte {start}: Push nested too deep")
                    stack.append(state.copy())
                elif tag == 0xB:
                    if not stack:
                        raise DescriptorError(f"byte {start}: Pop without Push")
                    state = stack.pop()
                else:
                    raise DescriptorError(f"byte {start}: unknown global item tag 0x{tag:x}")
            elif item_type == 2:  # local
                extended = value if size == 4 else (state.usage_page << 16) | value
                if tag == 0x0:
                    if len(local_usages) >= MAX_USAGES_PER_ITEM:
                        raise DescriptorError(
                            f"byte {start}: more than {MAX_USAGES_PER_ITEM} usages"
                        )
                    local_usages.append(extended)
                elif tag == 0x1:
                    usage_min = extended
                elif tag == 0x2:
                    if usage_min is None:
                        raise DescriptorError(f"byte {start}: Usage Maximum without Usage Minimum")
                    if extended < usage_min or (extended >> 16) != (usage_min >> 16):
                        raise DescriptorError(
                            f"byte {start}: usage range 0x{usage_min:x}..0x{extended:x} is empty "
                            "or crosses a usage page"
                        )
                    if len(local_usages) + extended - usage_min + 1 > MAX_USAGES_PER_ITEM:
                        raise DescriptorError(
                            f"byte {start}: more than {MAX_USAGES_PER_ITEM} usages"
                        )
                    local_usages.extend(range(usage_min, extended + 1))
                    usage_min = None
                # Designators, strings and delimiters carry nothing a layout needs.
            else:
                raise DescriptorError(f"byte {start}: reserved item type in prefix 0x{prefix:02x}")

        if collections:
            raise DescriptorError(
                f"{len(collections)} collection(s) not closed at end of descriptor"
            )
        reports: dict[tuple[str, int], ReportLayout] = {}
        for key, report_fields in fields.items():
            reports[key] = ReportLayout(key[0], key[1], report_fields, bit_cursor[key])
        ids = {rid for _, rid in reports}
        if 0 in ids and len(ids) > 1:
            raise DescriptorError("descriptor mixes reports with and without a Report ID")
        return cls(data, reports)

    @staticmethod
    def _main_field(
        start: int,
        kind: str,
        flags: int,
        state: _Globals,
        local_usages: list[int],
        cursor: int,
        collections: tuple[int, ...],
    ) -> Field | None:
        if state.report_count == 0:
            return None
        if state.report_size == 0:
            raise DescriptorError(f"byte {start}: {kind} item before any Report Size")
        logical_min = state.logical_min
        # Like the kernel: a maximum is read as signed only when the minimum is negative.
        logical_max = state.logical_max
        max_size = state.logical_max_size
        if logical_min < 0:
            logical_max = _signed(logical_max, max_size)
        physical_min, physical_max = state.physical_min, state.physical_max
        physical_max_size = state.physical_max_size
        if physical_min < 0:
            physical_max = _signed(physical_max, physical_max_size)
        if physical_min == 0 and physical_max == 0:  # undefined: physical = logical
            physical_min, physical_max = logical_min, logical_max
        is_constant = bool(flags & FLAG_CONSTANT)
        if not is_constant and logical_min > logical_max:
            raise DescriptorError(
                f"byte {start}: {kind} item with Logical Minimum {logical_min} > "
                f"Logical Maximum {logical_max}"
            )
        usages: tuple[int, ...]
        if is_constant:
            usages = ()
        elif flags & FLAG_VARIABLE:
            if not local_usages:
                usages = (0,) * state.report_count
            else:
                # Fewer usages than elements: the last usage applies to the rest (HID 6.2.2.8).
                missing = state.report_count - len(local_usages)
                padded = local_usages + [local_usages[-1]] * missing
                usages = tuple(padded[: state.report_count])
        else:
            usages = tuple(local_usages)
        return Field(
            kind=kind,
            report_id=state.report_id,
            bit_offset=cursor + (8 if state.report_id else 0),
            bit_size=state.report_size,
            count=state.report_count,
            flags=flags,
            usages=usages,
            logical_min=logical_min,
            logical_max=logical_max,
            physical_min=physical_min,
            physical_max=physical_max,
            unit=state.unit,
            unit_exponent=state.unit_exponent,
            collections=collections,
        )
