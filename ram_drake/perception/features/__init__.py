"""Feature backends behind one interface (base.FeatureBackend); make_backend builds one by name."""
