"""``python -m shepherd2d._engine --check``: the hand-written struct layouts against the
installed binary's debug information, and the runtime self-check's guard."""

from __future__ import annotations

from pathlib import Path

import cffi
import pytest

from shepherd2d._engine import layout, layout_check
from shepherd2d._engine.selfcheck import check_layout


def planted(old: str, new: str) -> cffi.FFI:
    """The layout's declarations with ``old`` replaced by ``new`` (a field moved)."""
    assert old in layout.CDEF
    ffi = cffi.FFI()
    ffi.cdef(layout.CDEF.replace(old, new))
    return ffi


@pytest.mark.slow
def test_the_installed_binary_agrees_with_every_declared_field(capsys):
    assert layout_check.main(["--check"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("all ") and "declared fields agree" in out[0]
    lines, compared = layout_check.check()
    assert lines == [] and compared > 100


@pytest.mark.slow
def test_a_field_moved_inside_a_union_is_found():
    swapped = planted("unsigned int stamp; int arrayIndex;", "int arrayIndex; unsigned int stamp;")
    lines, _ = layout_check.check(ffi=swapped)
    assert lines == [
        "struct Node.node.leaf.arrayIndex: offset 0 declared, 4 in the binary",
        "struct Node.node.leaf.stamp: offset 4 declared, 0 in the binary",
    ]


@pytest.mark.slow
def test_a_shifted_field_and_a_wrong_size_are_found(capsys):
    shifted = planted("double curr_dt;", "double pad; double curr_dt;")
    lines, _ = layout_check.check(ffi=shifted)
    assert "Space.pad: not a field of cpSpace in the binary" in lines
    assert any(line.startswith("Space.curr_dt: offset ") for line in lines)
    grown = planted("uint32_t id; };", "uint32_t id; uint32_t spare[4]; };")
    lines, _ = layout_check.check(ffi=grown)
    assert any(line.startswith("struct Pair: size ") for line in lines)


def test_the_runtime_self_check_refuses_a_shifted_field():
    shifted = planted("double curr_dt;", "double pad; double curr_dt;")
    assert check_layout(shifted) == "the space struct differs from the expected one"
    assert check_layout() == ""


@pytest.mark.parametrize("kind", ["missing", "not_elf", "folder"])
def test_an_unreadable_binary_is_one_line_and_exit_2(tmp_path: Path, capsys, kind):
    path = {"missing": tmp_path / "nope.so", "not_elf": tmp_path / "x.so", "folder": tmp_path}[kind]
    if kind == "not_elf":
        path.write_bytes(b"not an ELF file at all")
    assert layout_check.main(["--check", "--binary", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"layout check: {path}")


def test_a_binary_without_debug_information_is_refused(tmp_path: Path, capsys):
    import shutil
    import subprocess

    strip = shutil.which("strip")
    if strip is None:
        pytest.skip("no strip(1) on this machine")
    from pymunk import _chipmunk

    stripped = tmp_path / "stripped.so"
    shutil.copy(_chipmunk.__file__, stripped)
    subprocess.run([strip, "--strip-debug", str(stripped)], check=True)
    assert layout_check.main(["--check", "--binary", str(stripped)]) == 2
    assert "carries no debug information" in capsys.readouterr().err
