"""The object-state readout: image slots -> object positions and names (the camera-to-state
agent's bridge), its training and its consistency term for SlotDiT training."""
