"""The control core: pure, vectorised numpy functions, no I/O, no clock, no globals.

Every function takes arrays shaped ``(..., N, 3)`` (a leading batch axis allowed), SI units, the
mission frame of the article (x along the tunnel, y left, z up). The simulator, the bench and the
live runtime call these same functions.
"""
