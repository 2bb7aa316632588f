"""Readers of raw RobotCar and nuScenes logs."""
