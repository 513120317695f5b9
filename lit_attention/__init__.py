"""lit-attention: behavioural cloning with visual attention for robot control."""

__version__ = "0.1.0"
