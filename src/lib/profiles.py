"""Parameter profiles: ``params.yaml`` is the default; ``profiles/<name>.yaml`` overlays it.

``python -m lib.profiles run smoke`` (what ``make repro PROFILE=smoke`` calls) writes the
default params merged with the smoke overlay into ``params.yaml`` and runs ``dvc repro``;
``git checkout params.yaml`` returns to the default. An overlay may only change keys that
the default has, so a typo fails loudly instead of being ignored.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from lib.stage import StageError, load_params, project_root

DEFAULT = "default"
HEADER = (
    "# Profile {name}: written by `make repro PROFILE={name}` from the default params.yaml and\n"
    "# profiles/{name}.yaml. `git checkout params.yaml` restores the default profile.\n"
)


def available_profiles(root: Path | None = None) -> list[str]:
    """``default`` plus every ``profiles/*.yaml``."""
    root = root or project_root()
    return [DEFAULT, *sorted(p.stem for p in (root / "profiles").glob("*.yaml"))]


def load_overlay(name: str, root: Path | None = None) -> dict[str, Any]:
    """The overlay of profile ``name`` (``{}`` for the default)."""
    root = root or project_root()
    if name == DEFAULT:
        return {}
    path = root / "profiles" / f"{name}.yaml"
    if not path.is_file():
        known = ", ".join(available_profiles(root))
        raise StageError(f"unknown profile {name!r}; known profiles: {known}")
    overlay = yaml.safe_load(path.read_text()) or {}
    if not isinstance(overlay, dict):
        raise StageError(f"{path} must hold a mapping")
    return overlay


def merge(base: Mapping[str, Any], overlay: Mapping[str, Any], where: str = "") -> dict[str, Any]:
    """``base`` with ``overlay``'s values; mappings merge key by key, other values replace."""
    merged = copy.deepcopy(dict(base))
    for key, value in overlay.items():
        path = f"{where}{key}"
        if key not in merged:
            raise StageError(f"profile sets {path!r}, which the default params.yaml does not have")
        if isinstance(value, Mapping) != isinstance(merged[key], Mapping):
            kinds = ("a section", "a value")
            have, give = (
                kinds[not isinstance(merged[key], Mapping)],
                kinds[not isinstance(value, Mapping)],
            )
            raise StageError(f"profile sets {path!r} to {give}, but the default has {have} there")
        if isinstance(value, Mapping):
            merged[key] = merge(merged[key], value, f"{path}.")
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def profile_params(name: str, default_params: Mapping[str, Any], root: Path | None = None) -> dict:
    """The full parameter set of profile ``name`` given the default parameters."""
    params = merge(default_params, load_overlay(name, root))
    params["profile"] = name
    return params


def current_profile(root: Path | None = None) -> str:
    """Which profile ``params.yaml`` holds now (its ``profile`` key)."""
    return str(load_params(root).get("profile", DEFAULT))


def default_params(root: Path | None = None) -> dict[str, Any]:
    """The default profile's parameters: ``params.yaml`` when it holds them, else the
    committed ``params.yaml`` (git), so a profile is always built from the default."""
    root = root or project_root()
    if current_profile(root) == DEFAULT:
        return load_params(root)
    try:
        text = subprocess.run(
            ["git", "show", "HEAD:params.yaml"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError) as error:
        raise StageError(
            "params.yaml holds another profile and the committed default cannot be read from "
            f"git ({error}); restore the default params.yaml first"
        ) from None
    params = yaml.safe_load(text) or {}
    if params.get("profile", DEFAULT) != DEFAULT:
        raise StageError("the committed params.yaml is not the default profile")
    return params


def apply_profile(name: str, root: Path | None = None) -> Path:
    """Write profile ``name`` into ``params.yaml``: the default with the overlay, rebuilt
    every time, so an edit to ``profiles/<name>.yaml`` always takes effect."""
    root = root or project_root()
    held = current_profile(root)
    if held not in (DEFAULT, name):
        raise StageError(
            f"params.yaml holds profile {held!r}; run `git checkout params.yaml` first to "
            f"return to the default, then `make repro PROFILE={name}`"
        )
    params = profile_params(name, default_params(root), root)
    path = root / "params.yaml"
    path.write_text(HEADER.format(name=name) + yaml.safe_dump(params, sort_keys=False))
    return path


def repro(root: Path | None = None, extra_args: list[str] | None = None) -> int:
    """Run ``dvc repro`` with this interpreter's environment first on PATH."""
    root = root or project_root()
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    command = [sys.executable, "-m", "dvc", "repro", *(extra_args or [])]
    return subprocess.call(command, cwd=root, env=env)


def run(name: str, root: Path | None = None) -> int:
    """Switch ``params.yaml`` to profile ``name`` (if it is not the default) and reproduce."""
    root = root or project_root()
    if name == DEFAULT:
        held = current_profile(root)
        if held != DEFAULT:
            raise StageError(
                f"params.yaml holds profile {held!r}; `git checkout params.yaml` restores the "
                "default profile (or run `make repro PROFILE=" + held + "`)"
            )
    else:
        apply_profile(name, root)
    print(f"profile {name}: dvc repro in {root}")
    return repro(root)


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m lib.profiles run|apply|show <profile>``."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or args[0] not in {"run", "apply", "show"}:
        print("usage: python -m lib.profiles run|apply|show <profile>", file=sys.stderr)
        return 2
    verb, name = args
    try:
        if verb == "run":
            return run(name)
        if verb == "apply":
            print(apply_profile(name))
            return 0
        root = project_root()
        default = load_params(root) if current_profile(root) == DEFAULT else None
        if default is None:
            raise StageError("`show` needs the default params.yaml in place")
        print(yaml.safe_dump(profile_params(name, default, root), sort_keys=False))
        return 0
    except StageError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
