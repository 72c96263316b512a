"""The mechanism model (installed as ``labrig.analysis.model``): four-bar kinematics and kinetostatics, the
spring remedy, clearance-joint contact dynamics, the flexible coupler, and the model's sensor signals.

Pure physics on numpy arrays: imports the rig's facts (:mod:`labrig.rig`) and nothing of sessions,
acquisition, drivers or the CLI.
"""
