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
    workers: 1        # fast mode: frames solved at once, one process each; 2 on a free 2-core machine (1 .. 8)
