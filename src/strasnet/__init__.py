"""strasnet: kinematic-bottleneck pose regression of flexible surgical instruments."""
__version__ = "0.1.0"
