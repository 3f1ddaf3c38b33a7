"""Unit conversion constants, in one place (SI inside the package; conversions at the edges)."""

SECONDS_PER_HOUR = 3600.0
"""Seconds in an hour."""
HOURS_PER_DAY = 24.0
"""Hours in a day."""
SECONDS_PER_DAY = HOURS_PER_DAY * SECONDS_PER_HOUR
"""Seconds in a day."""
MM_PER_M = 1000.0
"""Millimetres in a metre."""
MM_PER_DAY_TO_M_PER_S = 1.0 / (MM_PER_M * SECONDS_PER_DAY)
"""Factor from a rate in mm/day to a flux in m/s."""
