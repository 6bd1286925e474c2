"""Dexterous manipulation envs on Newton (``WarpHandReorient-v0``)."""
