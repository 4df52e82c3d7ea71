"""Faults, bad inputs and kills, fed through the whole stack."""
