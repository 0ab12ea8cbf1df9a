"""Rotation and camera geometry shared by the renderer, the estimators and the tools."""
