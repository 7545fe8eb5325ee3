"""sinaflex_master_analysis.workspace."""
