"""Outputs: the report (statistics, tables, figures), rerun recordings and the viewer."""
