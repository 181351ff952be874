"""The FMUs calib ships (and the CasADi models beside them), installed as package data.

Built from models/ by ``calib fmu build``; ``python -m calib.toolchain.check`` keeps them in step
with their Modelica sources. Find them with :func:`calib.problems.shipped_fmu`.
"""
