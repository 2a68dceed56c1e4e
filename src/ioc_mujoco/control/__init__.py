"""Controllers: the protocol every controller implements (``protocol``), the paper's neural
controller (``neural``), the baselines (``baselines``), the registry that builds one from a
scenario or a user's ``package.module:Class`` (``registry``) and the neural controller's
linear stability diagnosis (``stability``)."""
