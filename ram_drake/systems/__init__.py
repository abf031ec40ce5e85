"""Drake LeafSystems that adapt perception and control to ports, and diagram utilities."""
