"""Recorder node, bag analysis and plots, identification tools."""
