"""Process launcher for the full stack (``hermite-vla stack``)."""
