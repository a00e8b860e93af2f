"""The live display (docs/display.md; Pollard 2003 fig. 1.2 and ch. IV.D): a web page served by
the companion itself and a MAVProxy module that draw own ship, its track and the predicted
path.

- ``model``: sans-I/O; turns the pipeline's events into bounded display frames;
- ``server``: a stdlib HTTP server thread serving the page and the frames as Server-Sent
  Events;
- ``sink``: the two joined, as the consumer ``companion run / replay / demo`` feed;
- ``mavproxy_companion``: the MAVProxy module (``module load companion.display.mavproxy_companion``).
"""
