"""Running a scenario: per-step inputs (``inputs``), the rows' columns (``rows``), the signal
chain (``chain``), the stepping engine in Python (``engine``, with what both engines share in
``arms``) and in C (``kernel``), streamed summary metrics (``metrics``) and the Result
(``result``)."""
