"""The struct layouts of :mod:`.layout` against the installed pymunk binary's debug
information: the mechanical half of upgrading pymunk.

    python -m shepherd2d._engine --check [--binary PATH]

pymunk's wheels ship ``_chipmunk`` with DWARF debug information, which records every
struct's fields with their offsets and sizes as the compiler laid them out.  This reads it
(with pyelftools, the ``dev`` extra) and compares, field by field and recursively into
nested structs and unions, every declaration of :data:`.layout.CDEF` (named in the binary
as :data:`.layout.STRUCT_NAMES` says) and the two pymunk structs the fast physics path
writes (``pmFloatArray``, ``pmBatchedData``, as pymunk's own cffi declares them).  For the
structs the restore allocates (:data:`SIZED`) the whole size must agree too.

Prints one line per difference and a summary; exit status 0 when everything agrees, 1 when
something differs (the snapshot kernels must not run on that binary: fix :mod:`.layout`
and re-run the checklist of docs/design.md), 2 when the binary or its debug information
cannot be read (one line saying why).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cffi

from . import layout

SIZED = ("Bin", "struct Pair", "Contact", "struct Arbiter")
"""Declarations whose whole size the restore relies on (it allocates them): their size
must be the binary's, not only their fields' offsets."""

PYMUNK_STRUCTS = {"pmFloatArray": "pmFloatArray", "pmBatchedData": "pmBatchedData"}
"""pymunk's own structs (declared in its cffi module) that the fast path writes."""


class LayoutCheckError(Exception):
    """The binary or its debug information could not be read (the message says why)."""


@dataclass(frozen=True)
class Field:
    """A struct member as laid out: its byte offset and size, and its own members when it
    is a struct or union."""

    offset: int
    size: int
    members: dict[str, Field] | None = None


# ---------------------------------------------------------------------- the binary's side


def _die_size(die: Any) -> int | None:
    """Byte size of the type ``die`` names, following typedefs and qualifiers."""
    while die is not None:
        if "DW_AT_byte_size" in die.attributes:
            return int(die.attributes["DW_AT_byte_size"].value)
        if die.tag == "DW_TAG_array_type":
            return None
        if "DW_AT_type" not in die.attributes:
            return None
        die = die.get_DIE_from_attribute("DW_AT_type")
    return None


def _aggregate(die: Any) -> Any:
    """The struct or union DIE behind ``die`` (through typedefs and qualifiers), or None."""
    while die is not None:
        if die.tag in ("DW_TAG_structure_type", "DW_TAG_union_type"):
            return die
        if die.tag == "DW_TAG_pointer_type" or "DW_AT_type" not in die.attributes:
            return None
        die = die.get_DIE_from_attribute("DW_AT_type")
    return None


def _members(die: Any) -> dict[str, Field]:
    out: dict[str, Field] = {}
    for child in die.iter_children():
        if child.tag != "DW_TAG_member" or "DW_AT_name" not in child.attributes:
            continue
        location = child.attributes.get("DW_AT_data_member_location")
        at = int(location.value) if location is not None and isinstance(location.value, int) else 0
        kind = child.get_DIE_from_attribute("DW_AT_type")
        inner = _aggregate(kind)
        size = _die_size(kind) or 0
        nested = _members(inner) if inner is not None else None
        out[child.attributes["DW_AT_name"].value.decode()] = Field(at, size, nested)
    return out


def binary_structs(path: Path, names: Iterable[str]) -> dict[str, Field]:
    """The structs (or typedefs of structs) ``names`` as the DWARF of the shared library at
    ``path`` lays them out: name -> Field (offset 0) with its members; a
    :class:`LayoutCheckError` when the file or its debug information cannot be read."""
    try:
        from elftools.elf.elffile import ELFFile
    except ImportError:
        raise LayoutCheckError(
            "reading debug information needs pyelftools (pip install pyelftools; the dev extra)"
        ) from None
    wanted = set(names)
    found: dict[str, Field] = {}
    try:
        with open(path, "rb") as stream:
            elf = ELFFile(stream)
            if not elf.has_dwarf_info():
                raise LayoutCheckError(f"{path}: carries no debug information")  # stripped
            for unit in elf.get_dwarf_info().iter_CUs():
                for die in unit.iter_DIEs():
                    if die.tag not in ("DW_TAG_structure_type", "DW_TAG_typedef"):
                        continue
                    name_attr = die.attributes.get("DW_AT_name")
                    if name_attr is None:
                        continue
                    name = name_attr.value.decode()
                    if name not in wanted or name in found:
                        continue
                    aggregate = _aggregate(die)
                    if aggregate is None or "DW_AT_byte_size" not in aggregate.attributes:
                        continue  # a declaration only; the definition comes elsewhere
                    size = int(aggregate.attributes["DW_AT_byte_size"].value)
                    found[name] = Field(0, size, _members(aggregate))
                if len(found) == len(wanted):
                    break
    except OSError as exc:
        raise LayoutCheckError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    except LayoutCheckError:
        raise
    except Exception as exc:  # a file that is not ELF, or damaged debug information
        raise LayoutCheckError(f"{path}: not a readable ELF file ({exc})") from None
    if not found:  # stripped: what DWARF is left describes no struct
        raise LayoutCheckError(f"{path}: carries no debug information for Chipmunk's structs")
    return found


# ---------------------------------------------------------------------- our side


def _ffi_fields(ffi: cffi.FFI, ctype: Any) -> dict[str, Field]:
    out: dict[str, Field] = {}
    for name, field in ctype.fields or ():
        kind = field.type
        nested = _ffi_fields(ffi, kind) if kind.kind in ("struct", "union") else None
        out[name] = Field(int(field.offset), int(ffi.sizeof(kind)), nested)
    return out


def declared_structs(ffi: cffi.FFI, names: Iterable[str]) -> dict[str, Field]:
    """The declarations ``names`` of ``ffi`` in the same form as :func:`binary_structs`."""
    out = {}
    for name in names:
        ctype = ffi.typeof(name)
        out[name] = Field(0, int(ffi.sizeof(ctype)), _ffi_fields(ffi, ctype))
    return out


# ---------------------------------------------------------------------- the comparison


def _compare(where: str, ours: Field, theirs: Field) -> Iterator[str]:
    if ours.offset != theirs.offset:
        yield f"{where}: offset {ours.offset} declared, {theirs.offset} in the binary"
    if ours.size != theirs.size:
        yield f"{where}: size {ours.size} declared, {theirs.size} in the binary"
    if ours.members is not None and theirs.members is not None:
        for name, field in ours.members.items():
            other = theirs.members.get(name)
            if other is None:
                yield f"{where}.{name}: not a field in the binary"
            else:
                yield from _compare(f"{where}.{name}", field, other)


def differences(
    ours: dict[str, Field],
    theirs: dict[str, Field],
    names: dict[str, str],
    sized: Iterable[str] = SIZED,
) -> list[str]:
    """One line per field of ``ours`` (declaration -> Field) whose offset or size is not
    the binary's (``theirs``, keyed by the binary's names: ``names`` maps one to the other),
    or that the binary lacks; for ``sized`` declarations the whole size too."""
    lines: list[str] = []
    sized = set(sized)
    for declared, field in ours.items():
        binary_name = names[declared]
        other = theirs.get(binary_name)
        if other is None:
            lines.append(f"{declared}: the binary defines no {binary_name}")
            continue
        if declared in sized and field.size != other.size:
            lines.append(
                f"{declared}: size {field.size} declared, {other.size} in the binary "
                f"({binary_name})"
            )
        assert field.members is not None and other.members is not None
        for name, member in field.members.items():
            there = other.members.get(name)
            if there is None:
                lines.append(f"{declared}.{name}: not a field of {binary_name} in the binary")
            else:
                lines.extend(_compare(f"{declared}.{name}", member, there))
    return lines


def check(binary: Path | None = None, ffi: cffi.FFI | None = None) -> tuple[list[str], int]:
    """The differences between ``ffi`` (default :data:`.layout.FFI`) and pymunk's own
    structs on one side and the binary's DWARF on the other, and how many fields were
    compared.  ``binary``: the installed ``pymunk._chipmunk`` by default."""
    from pymunk import _chipmunk

    path = Path(binary if binary is not None else _chipmunk.__file__)
    names = dict(layout.STRUCT_NAMES)
    theirs = binary_structs(path, [*names.values(), *PYMUNK_STRUCTS.values()])
    ours = declared_structs(ffi if ffi is not None else layout.FFI, names)
    lines = differences(ours, theirs, names)
    pymunk_ours = declared_structs(_chipmunk.ffi, PYMUNK_STRUCTS)
    lines += differences(pymunk_ours, theirs, PYMUNK_STRUCTS, sized=PYMUNK_STRUCTS)
    compared = sum(len(f.members or {}) for f in (*ours.values(), *pymunk_ours.values()))
    return lines, compared


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m shepherd2d._engine",
        description="The engine room's maintenance commands.",
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="compare the struct layouts the snapshot kernels use with the installed pymunk "
        "binary's debug information (exit 0: all agree, 1: a field differs, 2: unreadable)",
    )
    parser.add_argument(
        "--binary",
        type=Path,
        default=None,
        help="the _chipmunk shared library to check (default: the installed pymunk's)",
    )
    args = parser.parse_args(argv)
    if not args.check:
        parser.print_help()
        return 0
    try:
        lines, compared = check(args.binary)
    except LayoutCheckError as exc:
        print(f"layout check: {exc}", file=sys.stderr)
        return 2
    import pymunk

    for line in lines:
        print(line)
    where = args.binary or f"pymunk {pymunk.version}"
    if lines:
        print(f"{len(lines)} differences in {compared} fields against {where}")
        return 1
    print(f"all {compared} declared fields agree with {where}")
    return 0
