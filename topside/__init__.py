"""Topside tools for the operator: the Tactical Decision Aid console (`console/`, `tda/`), the EOF-set builder and duct
analysis (`eof/`), and the ICEX20 replay report (`replay.py`)."""
