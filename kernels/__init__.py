"""The OpenCL sources of lsdflow, shipped as package data (found by lsdflow.resources.kernel_dir)."""
