"""Command line of the us-scan workspace (``usscan``) and its node orchestrator."""
