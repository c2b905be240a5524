"""Camera calibration helpers: the depth camera's pose from a frame of the robot itself."""

from .icp import CalibrationError, CalibrationResult, calibrate_camera, capsule_residuals

__all__ = ["CalibrationError", "CalibrationResult", "calibrate_camera", "capsule_residuals"]
