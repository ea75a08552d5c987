"""Bring-up of the finray suite: process supervisor, simulated world, demo."""
