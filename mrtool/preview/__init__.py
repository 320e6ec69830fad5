#: Supersampling factors accepted by preview --spp and a recipe's spp (a k x k grid of samples per
#: pixel, box filtered). Here, not in render, so that a recipe is validated without numpy.
SPP_VALUES = (1, 4, 9, 16, 25, 36, 49, 64)
#: The vertical fields of view the camera accepts, in degrees (narrower is a telescope, wider
#: than 170 distorts beyond use and 180 is no perspective at all).
FOV_RANGE = (0.5, 170.0)
