"""A low-pass disturbance observer as a rov_depth_control estimator plugin."""

from .observer import LowPassObserver

__all__ = ['LowPassObserver']
