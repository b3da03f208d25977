# confidence_node parameters (ranges and descriptions are declared in the node).
# Defaults are Karamalis et al. 2012 / MONAI's UltrasoundConfidenceMap.
/**:
  ros__parameters:
    alpha: 2.0        # depth attenuation, 1 - exp(-alpha d), d = 0 (top) .. 1 (bottom); (0 .. 20)
    beta: 90.0        # edge weight exp(-beta s) + 1e-5; (0.1 .. 1000)
    gamma: 0.05       # penalty on horizontal and diagonal edges; (0 .. 1)
    mode: fast        # fast: solver state kept between frames (same map as exact) | exact: stateless
    downsample: 1     # fast mode: solve on the image shrunk by this factor, 1 = full resolution (1 .. 8)
    solver: auto      # fast mode: auto (grid if its C kernel builds, else cholmod) | grid | cholmod
    threads: 1        # fast mode, grid solver: cores one frame's solve uses (1 .. 2)
    workers: 1        # fast mode: frames solved at once (1 .. 8, fixed at start-up)
    max_rate_hz: 0.0  # map at most this many frames per second of image time, skip the rest (0 = every frame)
    lockstep: false   # true: /sim/frame_done after each frame (the sim's lockstep)
    # On a machine given to this node alone: threads 2 (31 frames/s at 256 x 256, ~32 ms per frame)
    # or workers 2 (32 frames/s, ~60 ms per frame). In the full graph the other nodes need the cores.
