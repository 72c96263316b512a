"""Signals and physics: mechanism model and analysis of sessions (installed as ``labrig.analysis``). Never touches a serial port."""
