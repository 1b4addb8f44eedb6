"""The paper's experiment: building loop-less map-matching tasks, running the methods, reporting."""
