"""Visuomotor gaze model: head and eye pitch per gait cycle (Iwao et al. 2014)."""
