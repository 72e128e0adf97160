"""The SweepToTop environments: physics (``world``), bodies (``embodiments``), drawing (``render``), and the env (``sweep``)."""
