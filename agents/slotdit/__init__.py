"""SlotDiT: a text-conditioned diffusion transformer over object slots."""
