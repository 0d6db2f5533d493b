# ICL-NUIM intrinsics (negative fy: the dataset's y-up image convention), depth in 1/5000 m
fx: 481.2
fy: -480.0
cx: 319.5
cy: 239.5
depth_scale: 5000
