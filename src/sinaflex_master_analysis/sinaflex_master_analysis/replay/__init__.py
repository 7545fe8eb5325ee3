"""sinaflex_master_analysis.replay."""
