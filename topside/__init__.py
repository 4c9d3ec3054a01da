"""Topside tools for the operator: the ICEX20 replay report, and later the Tactical Decision Aid console."""
