"""The pipeline, one module a step, in the order the data moves:

capture -> segment -> fusion -> sampling -> neighbours -> encoder -> classifier,
composed by `flow`. Nothing here imports the web layer, torch or model_export.
"""
