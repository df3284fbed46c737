"""The ground-station side of hexlink itself: a small client over pymavlink that waits for acks and retries
(``client``: what the demo, scenario files and tests fly with), plans on the ground side (``plans``: missions,
fences and rally points from QGC WPL and ``.plan`` files, and MAVLink's mission protocol) and the one-shot
commands built on the client (``commands``: `hexlink arm | takeoff | land | mode | param | watch`)."""
