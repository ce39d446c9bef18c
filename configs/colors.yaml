# Default marker colours: the synthetic demo's "classic" palette (red thumb, green index,
# blue middle, yellow ring, magenta little). Re-tune for real markers: handrecon tune-colors.
# Hue: OpenCV 0-179 in 16 bins; sat_range inclusive; val_min: darkest trusted V.
markers:
  thumb:
    hue_bins: [100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
      0.0, 0.0, 16.0]
    selected_bins: [0, 15]
    sat_range: [150, 255]
    val_min: 40
  index:
    hue_bins: [0.0, 0.0, 0.0, 0.0, 0.0, 112.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
      0.0, 0.0, 0.0]
    selected_bins: [5, 6]
    sat_range: [144, 255]
    val_min: 40
  middle:
    hue_bins: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 115.0, 0.0, 0.0, 0.0,
      0.0, 0.0, 0.0]
    selected_bins: [9, 10]
    sat_range: [164, 255]
    val_min: 40
  ring:
    hue_bins: [0.0, 0.0, 114.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
      0.0, 0.0, 0.0]
    selected_bins: [2, 3]
    sat_range: [149, 255]
    val_min: 40
  little:
    hue_bins: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 112.0,
      0.0, 0.0]
    selected_bins: [13, 12]
    sat_range: [148, 255]
    val_min: 40
