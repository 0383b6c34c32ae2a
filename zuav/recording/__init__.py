"""MCAP recording and replay of the bus."""
