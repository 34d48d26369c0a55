"""Hardware layer: wire formats and drivers for the cell's devices (kept free of heavy imports)."""
