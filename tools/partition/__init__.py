"""Partition harness: real daemons in Linux network namespaces, faults on a timeline."""
