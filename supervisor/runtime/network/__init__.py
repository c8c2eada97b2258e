"""Network emulation: per-directed-link delay and loss models, and the delivery schedule."""
