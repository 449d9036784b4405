"""Controllers: fuzzy basis, RAFC, PID, and the MEMS adaptive fuzzy controller."""
