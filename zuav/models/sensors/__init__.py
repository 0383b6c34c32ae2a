"""Sensor models. Each takes true quantities and a noise stream and returns what a driver would report."""
