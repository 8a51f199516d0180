"""Offline simulation engine of the levitation rig, the sim node and the board emulator."""
