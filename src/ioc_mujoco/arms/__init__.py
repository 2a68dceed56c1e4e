"""Arms: what a controller may know of one (``protocol.Arm``), the MJCF conventions that make a
MuJoCo file a controllable arm (``mjcf``) and dynamics read off a compiled model (``dynamics``)."""
