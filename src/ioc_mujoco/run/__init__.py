"""Running a scenario: per-step inputs (``inputs``), the closed loop in Python (``loop``) and C
(``kernel``), streamed summary metrics (``metrics``) and the Result (``result``)."""
