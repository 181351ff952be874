"""The report templates, installed as package data (read by :mod:`calib.report.render`)."""
