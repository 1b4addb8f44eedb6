"""Figures (matplotlib, Agg backend): one module per kind of figure. Plotting never feeds back
into computation."""
