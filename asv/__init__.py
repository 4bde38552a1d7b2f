"""asv: the command line (``asv``) and the benchmarks; the system itself lives in the sibling packages."""

from pathlib import Path

#: The repository's configs/ folder (worlds, profiles, missions, plan library, service configs).
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
