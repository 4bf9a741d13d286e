"""tsgyro-rt: robust observer-based fixed-time SMC for a T-S fuzzy MEMS gyroscope.

Data flow: TOML design (:mod:`.design`) -> T-S model (:mod:`.model`) -> LMI
synthesis and verification (:mod:`.synth`) -> C header and JSON report
(:mod:`.export`) -> compiled C step (:mod:`.controller`) -> SIL and benchmarks.
"""

__version__ = "0.1.0"
