"""Constants shared by every layer: the degree in radians and standard gravity."""
import math

DEG = math.pi / 180.0  # rad per degree (degrees only at the edges, REP-103)
GRAVITY = 9.80665  # m/s^2, standard gravity
