"""Signal analysis (installed as ``labrig.analysis.signals``): crank cycles, impact peaks, bridge voltage to
microstrain, crank torque from motor current.

Pure functions on numpy arrays: imports the rig's facts (:mod:`labrig.rig`) and nothing of the model,
sessions, acquisition, drivers or the CLI.
"""
