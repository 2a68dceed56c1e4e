"""The paper's equations, numpy only: the RHONN's sigmoid (``rhonn``), the EKF training law
(``ekf``) and the inverse optimal control law with its cost terms (``inverse_optimal``).
Nothing here knows MuJoCo, files, scenarios or the command line."""
