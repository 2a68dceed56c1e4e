"""Arms: the MJCF conventions that make a MuJoCo file a controllable arm (``mjcf``) and
dynamics read off a compiled model (``dynamics``). What a controller may know of an arm is
``control.protocol.Arm``."""
