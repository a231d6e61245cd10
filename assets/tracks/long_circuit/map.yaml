image: map.png
resolution: 0.05
origin:
- -7.05
- -2.15
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
