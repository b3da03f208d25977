# segmentation_node parameters (ranges and descriptions are declared in the node; `ros2 param
# describe` shows them). Pixel spacing defaults match us_sim_bridge.image_plane.ImagePlane:
# 55 mm depth over 256 rows, 40 mm aperture over 256 columns.
/**:
  ros__parameters:
    model_path: ""           # U-Net weights file; "" = models/seroma_unet.pt committed with us_perception
    threshold: 0.5           # seroma probability cut, (0.01 .. 0.99)
    min_area_px: 20          # drop mask components smaller than this many pixels (0 .. 1e6)
    row_spacing_m: 0.00021484375   # depth per row, m (1e-6 .. 0.01)
    col_spacing_m: 0.00015625      # lateral per column, m (1e-6 .. 0.01)
    probe_frame: probe       # frame_id of /us/seroma
    num_threads: 1           # torch CPU threads for each frame (1 .. 64)
    lockstep: false          # true: /sim/frame_done after each frame (the sim's lockstep)
