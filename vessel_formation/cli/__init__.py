"""Offline command-line tools (no DDS): simulate, report, paper_table."""
