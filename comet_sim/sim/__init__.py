"""Layer 4, simulation loops: scenarios (:mod:`.scenario`), the closed walking loop (:mod:`.walk`)
and the MEMS gyroscope loop (:mod:`.gyro`)."""
