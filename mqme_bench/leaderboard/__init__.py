"""The leaderboard: submission folders (``submission``), their statistics (``stats``), the table (``build``)."""
