"""The built-in synthetic campus: road network, four seasonal sessions, simulated appearance."""
