"""SweepToTop: physics (``world``), bodies (``embodiments``), drawing (``render``), the env (``sweep``)."""
