"""The runtimes that step vehicles: the in-process batch runtime and (with agents) the distributed one."""
