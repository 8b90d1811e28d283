"""Active Scout: a quadrotor scout that builds a NeRF of an unknown city online and uses
mutual information to find and track ground targets hiding behind buildings."""

__version__ = "0.1.0"
