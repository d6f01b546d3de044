"""World definitions: geometry, sensors, fitness and demonstrators, one module per task."""
