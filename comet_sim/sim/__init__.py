"""Layer 4, simulation loops: scenarios (:mod:`.scenario`) and the closed walking loop (:mod:`.walk`)."""
