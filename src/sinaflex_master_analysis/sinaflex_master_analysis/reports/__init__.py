"""sinaflex_master_analysis.reports."""
