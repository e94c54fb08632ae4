"""Parameter profiles: overlays on the default params.yaml."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from lib import profiles
from lib.stage import StageError, load_params


def test_merge_replaces_leaves_and_keeps_the_rest() -> None:
    base = {"a": 1, "s": {"x": 1, "y": [1, 2]}}
    assert profiles.merge(base, {"s": {"y": [3]}}) == {"a": 1, "s": {"x": 1, "y": [3]}}
    assert base == {"a": 1, "s": {"x": 1, "y": [1, 2]}}


def test_merge_rejects_keys_the_default_lacks() -> None:
    with pytest.raises(StageError, match="s.typo"):
        profiles.merge({"s": {"x": 1}}, {"s": {"typo": 2}})


@pytest.mark.parametrize("name", ["smoke", "thesis"])
def test_shipped_profiles_overlay_the_default(project_root: Path, name: str) -> None:
    default = load_params(project_root)
    assert default["profile"] == "default"
    params = profiles.profile_params(name, default, project_root)
    assert params["profile"] == name
    assert set(params) == set(default)


def _copy_project(project_root: Path, tmp_path: Path) -> Path:
    for name in ("dvc.yaml", "params.yaml"):
        shutil.copy(project_root / name, tmp_path / name)
    shutil.copytree(project_root / "profiles", tmp_path / "profiles")
    return tmp_path


def test_apply_profile_writes_params_and_refuses_to_stack(project_root, tmp_path) -> None:
    root = _copy_project(project_root, tmp_path)
    profiles.apply_profile("smoke", root)
    text = (root / "params.yaml").read_text()
    assert text.startswith("# Profile smoke")
    assert yaml.safe_load(text)["profile"] == "smoke"
    with pytest.raises(StageError, match="git checkout params.yaml"):
        profiles.apply_profile("thesis", root)
    with pytest.raises(StageError, match="holds profile 'smoke'"):
        profiles.run("default", root)


def test_unknown_profile_lists_known(project_root: Path) -> None:
    with pytest.raises(StageError, match="default, smoke, thesis"):
        profiles.load_overlay("fast", project_root)


def test_merge_refuses_a_value_for_a_section_and_back() -> None:
    with pytest.raises(StageError, match="'s' to a value, but the default has a section"):
        profiles.merge({"s": {"x": 1}}, {"s": 3})
    with pytest.raises(StageError, match="'a' to a section, but the default has a value"):
        profiles.merge({"a": 1}, {"a": {"x": 1}})


def _git_project(project_root: Path, tmp_path: Path) -> Path:
    import subprocess

    root = _copy_project(project_root, tmp_path)
    for args in (
        ["init", "-q"],
        ["add", "params.yaml"],
        ["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "default"],
    ):
        subprocess.run(["git", *args], cwd=root, check=True)
    return root


def test_reapplying_a_profile_picks_up_edits_to_its_overlay(project_root, tmp_path) -> None:
    root = _git_project(project_root, tmp_path)
    profiles.apply_profile("smoke", root)
    overlay = yaml.safe_load((root / "profiles" / "smoke.yaml").read_text())
    overlay["seed"] = 4242
    (root / "profiles" / "smoke.yaml").write_text(yaml.safe_dump(overlay))
    profiles.apply_profile("smoke", root)  # already applied: rebuilt from the committed default
    params = load_params(root)
    assert params["seed"] == 4242 and params["profile"] == "smoke"
    default = yaml.safe_load((project_root / "params.yaml").read_text())
    assert params["decode"] == profiles.merge(default, overlay)["decode"]
