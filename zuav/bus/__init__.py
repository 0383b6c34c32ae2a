"""The Zenoh bus: key expressions, message types, codec, sessions and the lockstep agent shell."""
