"""The tuning-result files of lsdflow, shipped as package data (found by lsdflow.resources.tuning_dir)."""
