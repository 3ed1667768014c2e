"""Device drivers behind the plant contract (``plant_hw``), and the rig simulator."""
