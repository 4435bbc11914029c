"""Correction limits, kinematic feasibility, distribution to application robots."""
