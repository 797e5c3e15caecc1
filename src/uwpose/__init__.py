"""uwpose: underwater 6-DOF camera pose regression from single images."""

__version__ = "0.1.0"
