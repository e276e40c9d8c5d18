"""The mapping core (kernels/mapping/) as the host sees it: launchers, layout, codes, params."""
