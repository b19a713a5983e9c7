"""Demonstrators for ej-gym: motion planners and policies that produce input signals ``v(t)``.

This package depends on :mod:`ej_gym`, never the other way round (DESIGN.md section 9). Its
modules (OMPL demonstrators, path smoothing, SB3 policies) arrive with their issues.
"""
