"""Retargeting: human frames in, NAO targets out (scaling, joint mapping, CoM, base, support)."""
