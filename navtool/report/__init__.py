"""Metrics, plots and report writers for fused logs."""
