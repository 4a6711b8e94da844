"""The only place that converts between numpy/tubemesh objects and VTK objects."""
