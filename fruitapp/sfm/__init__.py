"""Structure from motion and the fruit in 3D: pycolmap on the paper's fruit-focused images (colmap,
fruitfocus), long passes in chunks merged into one frame (chunks, merge), SfM on KLT points (klt),
keyframes and the frames between registered to them (keyframes, register), and each track's 3D
centre, depth and size (landmarks).

Modules: colmap, fruitfocus, merge, chunks, klt, register, keyframes, landmarks.
"""
