"""Synthetic capture generators (pure Python: numpy, OpenCV, Pillow)."""
