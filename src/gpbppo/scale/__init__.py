"""Scale-out: studies and sweeps as coarse tasks, run in process or on Ray."""
