"""Simulators of one car on one track, behind one interface (`base.Simulator`)."""
