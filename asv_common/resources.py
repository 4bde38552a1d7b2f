"""The shipped configuration files (worlds, controller profiles, missions, plan library, service
configs, the JSBSim aircraft), wherever asv is installed.

The repository's ``configs/`` folder is installed as the data-only package ``asv_configs``
(pyproject.toml: ``package-dir``), so a regular ``pip install`` works from any folder, and an editable
install reads the checkout's files.  Found through ``importlib.resources``; the result is always a real
directory on disk (JSBSim and the config files' relative paths need one).

Consumes nothing; produces ``config_dir()`` and ``config_path("profiles.yaml")``.
"""

from __future__ import annotations

import importlib.util
from importlib import resources
from pathlib import Path

#: The package the repository's configs/ folder is installed as.
CONFIG_PACKAGE = "asv_configs"
#: A file every installation has (used to find the directory of a namespace package).
_MARKER = "profiles.yaml"


class ConfigFilesMissing(FileNotFoundError):
    """The shipped configuration files are not where the installation should have put them."""


def config_dir() -> Path:
    """The directory of the shipped configuration files (a real path)."""
    try:
        root = resources.files(CONFIG_PACKAGE)
    except ModuleNotFoundError:
        raise ConfigFilesMissing(f"the package {CONFIG_PACKAGE!r} (asv's configs/) is not installed: "
                                 "reinstall asv (pip install .)") from None
    except NotADirectoryError:
        # Python 3.11 with setuptools' editable finder: the namespace path holds a path-hook entry
        # that importlib.resources cannot multiplex; the package's own search locations are real
        root = None
    if isinstance(root, Path):
        return root
    # configs/ has no __init__.py (it holds YAML only), so it is a namespace package: look through
    # its search locations for the folder that holds the files
    spec = importlib.util.find_spec(CONFIG_PACKAGE)
    for location in (spec.submodule_search_locations or []) if spec is not None else []:
        folder = Path(location)
        if (folder / _MARKER).is_file():
            return folder
    raise ConfigFilesMissing(f"cannot find asv's configuration files ({_MARKER}) in the package "
                             f"{CONFIG_PACKAGE!r}: reinstall asv (pip install .)")


def config_path(*parts: str) -> Path:
    """A shipped configuration file or folder, e.g. ``config_path("worlds", "plant.yaml")``.

    ``ConfigFilesMissing`` if it does not exist (an incomplete installation).
    """
    path = config_dir().joinpath(*parts)
    if not path.exists():
        raise ConfigFilesMissing(f"asv's configuration file {'/'.join(parts)} is missing from {path.parent}: "
                                 "the installation is incomplete (reinstall asv)")
    return path


__all__ = ["CONFIG_PACKAGE", "ConfigFilesMissing", "config_dir", "config_path"]
