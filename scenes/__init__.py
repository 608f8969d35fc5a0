"""Mitsuba 3 scenes and the BSDF plugin that matches renderer/."""
