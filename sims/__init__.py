"""The SPH solver and the visuomotor gaze model."""
