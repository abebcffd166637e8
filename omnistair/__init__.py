"""omnistair: safe omnidirectional humanoid locomotion on stairs."""

__version__ = "0.1.0"
