"""Launchers of the processes a flight needs (``asv sim``, a PX4 SITL, ``asv companion``): shipped code used
by ``asv demo``, the benchmarks and the tests alike."""
