"""Command-line tools and the node orchestrator of the us-scan workspace (used by scripts/usscan)."""
