"""Geometry of poses and models: rigid transforms, symmetries and the rotation-axis primitive."""
