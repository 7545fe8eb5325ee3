"""sinaflex_master_analysis.bag."""
