"""U-Net seroma segmentation, image features and Karamalis confidence map, with their nodes."""
