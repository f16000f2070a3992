"""vnla: an offline toolkit for VNLA research (simulator, datasets, COM, agent, reports)."""

__version__ = "0.1.0"
