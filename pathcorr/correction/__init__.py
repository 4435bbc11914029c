"""Per-point correction: the paper's training (:mod:`.training`: S, J = S+ by SVD), eq. 7/8
(:mod:`.pointwise`), the noise of a per-point correction (:mod:`.point_noise`), the pipeline
from profiles to correction tables (:mod:`.pipeline`) and the transport-independent station
every robot request is a call of (:mod:`.station`).

Production code: nothing here imports the simulator.
"""
