"""Flight: the episode loop, the controller and the airframe, conditions and sensing, the record."""
