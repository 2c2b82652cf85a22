"""hl.example_mesh: the sample meshes inside the pymeshlab wheel, by name."""

import pytest

import hl
from hl.example_meshes import example_names


def test_example_mesh_is_the_cow_the_cli_uses():
    path = hl.example_mesh("cow")
    assert path.name == "cow.obj" and path.is_file()
    assert hl.load_mesh(path).n_vertices == 2904
    assert "cow" in example_names() and "bunny" in example_names()


def test_unknown_name_lists_the_ones_there_are():
    with pytest.raises(hl.InputError, match=r"example_mesh\('cat'\): no such sample mesh \(have: .*cow"):
        hl.example_mesh("cat")
    with pytest.raises(hl.InputError, match=r"^--example cat: no such sample mesh"):
        hl.example_mesh("cat", what="--example cat")
