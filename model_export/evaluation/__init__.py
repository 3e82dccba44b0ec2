"""The paper's evaluation (Stria & Hlavac, IROS 2018, Sec. IV) on the synthetic replicas.

`clouds` renders and fuses every replica configuration into a cache, `baselines` and
`depth_cnn` compute the comparison methods, `calibration` and `transfer` the extra studies,
`report` writes the tables and figures, and `run` does it all in one command.
"""
