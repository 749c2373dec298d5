"""The world: tunnel geometry, obstacles, and the one place frames are converted."""
