"""Files the mission layer reads and writes: plan.json, mission exports, atomic writers."""
