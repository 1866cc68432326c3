"""Device emulators that speak the real protocols on ptys and loopback sockets (for tests, demos and
rehearsing a stage day without the hardware)."""
