"""The one guarded file layer (carpalspec._files): confinement, links never followed, safe unique names,
a write checked before its rename. Generated cases: every place a link can stand, every kind of name."""

import os

import pytest
from hypothesis import given
from hypothesis import strategies as st

from carpalspec._files import atomic_path, atomic_write, remove, safe_name, unique_names, writing_into
from carpalspec.errors import OutputError


@given(st.text(min_size=0, max_size=120))
def test_a_safe_name_is_one_harmless_component(text):
    name = safe_name(text)
    assert name and "/" not in name and "\x00" not in name and "\\" not in name
    assert not name.startswith(".") and name not in (".", "..") and len(name) <= 80
    assert not any(ord(c) < 32 for c in name)


@given(st.lists(st.text(max_size=12), max_size=12))
def test_unique_names_are_unique_and_keep_their_order(names):
    out = unique_names(names)
    assert len(out) == len(names) and len({n.lower() for n in out}) == len(out)
    for given_name, made in zip(names, out):
        assert made.startswith(safe_name(given_name))


@pytest.fixture
def layout(tmp_path):
    out, outside = tmp_path / "out", tmp_path / "outside"
    (out / "sub").mkdir(parents=True)
    outside.mkdir()
    (outside / "keep_me.csv").write_text("precious\n")
    return out, outside


@pytest.mark.parametrize("where", ["file", "folder", "deep-folder"])
def test_a_link_in_the_output_folder_is_never_followed(layout, where):
    out, outside = layout
    if where == "file":
        (out / "table.csv").symlink_to(outside / "keep_me.csv")
        target = out / "table.csv"
    elif where == "folder":
        (out / "linked").symlink_to(outside, target_is_directory=True)
        target = out / "linked" / "keep_me.csv"
    else:
        (out / "sub" / "linked").symlink_to(outside, target_is_directory=True)
        target = out / "sub" / "linked" / "new" / "x.csv"
    with writing_into(out):
        with pytest.raises(OutputError, match="symbolic link"):
            with atomic_write(target) as handle:
                handle.write("overwritten\n")
        if where != "file":
            with pytest.raises(OutputError, match="symbolic link"):
                remove(target)
    assert (outside / "keep_me.csv").read_text() == "precious\n"
    assert sorted(p.name for p in outside.iterdir()) == ["keep_me.csv"]


def test_a_link_in_place_of_a_file_is_removed_itself(layout):
    out, outside = layout
    (out / "old.csv").symlink_to(outside / "keep_me.csv")
    with writing_into(out):
        remove(out / "old.csv")
    assert not (out / "old.csv").is_symlink() and (outside / "keep_me.csv").read_text() == "precious\n"


@pytest.mark.parametrize("name", ["../escaped.csv", "sub/../../escaped.csv", "/tmp/absolute-escape.csv"])
def test_a_target_outside_the_output_folders_is_refused(layout, name):
    out, _ = layout
    with writing_into(out), pytest.raises(OutputError, match="outside the outputs this run was given"):
        with atomic_write(out / name if not name.startswith("/") else name) as handle:
            handle.write("x")
    assert not (out.parent / "escaped.csv").exists() and not os.path.exists("/tmp/absolute-escape.csv")


def test_a_write_that_fails_its_check_keeps_the_old_file(tmp_path):
    target = tmp_path / "a.csv"
    target.write_text("old\n")

    def refuse(tmp):
        raise OutputError(f"cannot write {target}: the file written does not read back")

    with pytest.raises(OutputError, match="does not read back"):
        with atomic_path(target, verify=refuse) as tmp:
            tmp.write_text("new\n")
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]


def test_the_output_folder_itself_may_be_a_link_its_user_made(tmp_path):
    (tmp_path / "disk").mkdir()
    (tmp_path / "results").symlink_to(tmp_path / "disk", target_is_directory=True)
    with writing_into(tmp_path / "results"), atomic_write(tmp_path / "results" / "sub" / "t.csv") as handle:
        handle.write("x\n")
    assert (tmp_path / "disk" / "sub" / "t.csv").read_text() == "x\n"
