"""Examples of what a user adds to hexlink: ``my_controller``, an attitude/altitude controller of one's own,
flown with ``hexlink sitl --controller examples.my_controller:CascadedPD`` (docs/controllers.md)."""
