"""The live system around the tick: the fixed-rate loop and its pacing, the session, the
host parameters and the protocol of the operation cycle (ARCHITECTURE.md, "runtime/")."""
