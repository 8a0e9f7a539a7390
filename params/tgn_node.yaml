/**:
  ros__parameters:
    fixed_frame: map
