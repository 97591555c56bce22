"""Inertial navigation: noise-unit conversion, strapdown mechanization, alignment, the INS error model."""
