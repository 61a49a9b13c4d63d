"""Where FORMATION_PYTHON_ENV's site-packages are looked for (fmus/envfind.py: site_dirs), in
the layouts installations use; the C-host tests run an FMU through each of them."""

import os
import sys

import pytest

from fmus.envfind import site_dirs

pytestmark = pytest.mark.unit
V = f"{sys.version_info[0]}.{sys.version_info[1]}"


def test_each_layout_is_found(tmp_path):
    for layout in (f"lib/python{V}/site-packages", f"local/lib/python{V}/dist-packages",
                   f"lib64/python{V}/site-packages"):
        env = tmp_path / layout.split("/")[0] / "env"
        (env / layout).mkdir(parents=True)
        assert site_dirs(str(env)) == [str(env / layout)], layout


def test_debian_unversioned_folder_only_in_a_prefix_of_this_version(tmp_path):
    (tmp_path / "lib" / "python3" / "dist-packages").mkdir(parents=True)
    assert site_dirs(str(tmp_path)) == []  # another Python's (e.g. a 3.12 system's) numpy: not taken
    (tmp_path / "lib" / f"python{V}").mkdir()
    assert site_dirs(str(tmp_path)) == [str(tmp_path / "lib" / "python3" / "dist-packages")]


def test_a_venvs_lib64_link_is_one_folder(tmp_path):
    (tmp_path / "lib" / f"python{V}" / "site-packages").mkdir(parents=True)
    os.symlink("lib", tmp_path / "lib64")
    assert site_dirs(str(tmp_path)) == [str(tmp_path / "lib" / f"python{V}" / "site-packages")]
    assert site_dirs(str(tmp_path / "nowhere")) == []
