"""asv: the command line (``asv``) and the benchmarks; the system itself lives in the sibling packages.

The shipped configuration files (worlds, profiles, missions, plan library, service configs) are found
through ``asv_common.resources.config_path``, wherever asv is installed.
"""
