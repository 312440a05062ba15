"""Small shared utilities (timing and tables for the benchmark scripts)."""
