"""Where the packaged configs are (worlds, profiles, missions, plan library, service configs)."""

from __future__ import annotations

from pathlib import Path


def config_dir() -> Path:
    return Path(__file__).resolve().parent.parent / "configs"


def config_path(name: str) -> Path:
    return config_dir() / name
