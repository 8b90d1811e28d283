"""Recording: run folders (config, metrics tables, summary) and the MCAP episode log."""
