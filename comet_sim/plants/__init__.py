"""Layer 3, plants: the MuJoCo COMET-III model and runtime (:mod:`.comet3`), its
configuration (:mod:`.config`, no MuJoCo needed), and the MEMS gyroscope plant (:mod:`.gyro`).
"""
