"""Light, IMU and report decoding: raw USB frames to typed events (see ``decoder.events``)."""
