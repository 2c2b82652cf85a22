"""Third-party operations: found through the "hl.edits" entry-point group, run through hl-edit."""

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from edits import ENTRY_POINT_GROUP, EditPlugin, discover


def _install_toy_package(site: Path, entry_points: str) -> None:
    """A minimal installed distribution: a module plus its .dist-info with entry points."""
    (site / "toyedit.py").write_text(textwrap.dedent('''
        """A toy hl-edit plugin: turn the region inside out."""
        import numpy as np
        from edits import EditPlugin

        def invert(hm, gain=1.0):
            return hm.replace(p=np.clip(gain * (1.0 - hm.p), 0.0, 1.0).astype(np.float32))

        def _add_arguments(parser):
            parser.add_argument("--gain", type=float, default=1.0, help="scale of the inverted p")

        PLUGIN = EditPlugin(name="invert", summary="toy: swap the region and the rest",
                            add_arguments=_add_arguments, apply=lambda hm, args: invert(hm, args.gain))
        CLASH = EditPlugin(name="clash", summary="declares -o",
                           add_arguments=lambda p: p.add_argument("-o"), apply=lambda hm, args: hm)
    '''))
    info = site / "toyedit-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toyedit\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{entry_points}")


@pytest.fixture
def toy_site(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    _install_toy_package(site, "invert = toyedit:PLUGIN\nclash = toyedit:CLASH\n"
                               "broken = toyedit_missing:PLUGIN\n")
    return site


def _hl_edit(site, *args, cwd):
    env = {**__import__("os").environ, "PYTHONPATH": str(site)}
    return subprocess.run([sys.executable, "-m", "edits.cli", *args], capture_output=True, text=True,
                          cwd=cwd, env=env)


def test_builtins_register_through_the_entry_point_group():
    found = discover()
    for name in ("extrude", "stretch", "delete", "select", "subdivide", "remesh", "decimate", "transfer"):
        assert found[name].value == f"edits.{name}:PLUGIN"
        assert isinstance(found[name].plugin, EditPlugin)


def test_a_third_party_plugin_runs_through_the_cli(toy_site, tmp_path, sphere):
    from hl.highlighted_mesh import HighlightedMesh, write_mesh

    V, F = sphere
    write_mesh(tmp_path / "in.obj", V, F)
    p = (V[:, 0] > 0).astype(np.float32)
    np.save(tmp_path / "p.npy", p)

    listed = _hl_edit(toy_site, "--list", cwd=tmp_path)
    assert listed.returncode == 0, listed.stderr
    lines = {line.split()[0]: line for line in listed.stdout.splitlines()}
    assert "toy: swap the region and the rest" in lines["invert"]
    assert "failed to load" in lines["broken"] and "extrude" in lines  # one broken plugin breaks nothing else

    helped = _hl_edit(toy_site, "invert", "--help", cwd=tmp_path)
    assert helped.returncode == 0 and "--gain" in helped.stdout

    done = _hl_edit(toy_site, "invert", "in.obj", "--probabilities", "p.npy", "--gain", "0.5",
                    "then", "select", "--threshold", "0.4", "-o", "out.ply", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    out = HighlightedMesh.load(tmp_path / "out.ply")
    assert np.all(out.p == np.float32(0.5)) and np.all(out.V[:, 0] <= 0)

    for name, message in (("broken", "failed to load"), ("clash", "clashes with a common one")):
        bad = _hl_edit(toy_site, name, "in.obj", "--probabilities", "p.npy", "-o", "x.ply", cwd=tmp_path)
        assert bad.returncode == 2
        assert bad.stderr.strip().splitlines()[-1].startswith("hl-edit: error: ") and message in bad.stderr
