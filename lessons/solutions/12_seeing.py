"""Lesson 12: im2col for a stride s, and the answers to the lesson's questions."""

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view


def image_to_columns(x, kernel, stride):
    """one row per output pixel, by explicit loops: row (n, h, w) is x[n, s·h : s·h + kh, s·w : s·w + kw, :].ravel()"""
    (kh, kw), s = kernel, stride
    n, height, width, c = x.shape
    ho, wo = (height - kh) // s + 1, (width - kw) // s + 1
    columns = np.empty((n * ho * wo, kh * kw * c), x.dtype)
    row = 0
    for image in range(n):
        for h in range(ho):
            for w in range(wo):
                columns[row] = x[image, s * h:s * h + kh, s * w:s * w + kw, :].ravel()   # order (i, j, c)
                row += 1
    return columns


def image_to_columns_by_offsets(x, kernel, stride):
    """one strided view per kernel offset (i, j), x[:, i::s, j::s] cut to Ho × Wo, stacked on a new axis: the
    loop col2im_add runs backwards"""
    (kh, kw), s = kernel, stride
    n, height, width, c = x.shape
    ho, wo = (height - kh) // s + 1, (width - kw) // s + 1
    views = [x[:, i:i + s * ho:s, j:j + s * wo:s, :] for i in range(kh) for j in range(kw)]   # each (n, Ho, Wo, C)
    return np.stack(views, axis=3).reshape(n * ho * wo, kh * kw * c)                    # (n, Ho, Wo, kh·kw, C)


def image_to_columns_by_windows(x, kernel, stride):
    """NumPy's sliding_window_view, every s-th window kept, the window's axes moved before the channels"""
    (kh, kw), s = kernel, stride
    windows = sliding_window_view(x, (kh, kw), axis=(1, 2))[:, ::s, ::s]       # (n, Ho, Wo, C, kh, kw)
    return windows.transpose(0, 1, 2, 4, 5, 3).reshape(-1, kh * kw * x.shape[3])


def image_to_columns_ignoring_the_stride(x, kernel, stride):
    """every window, as if the stride were 1: (H − kh + 1)·(W − kw + 1) rows per image"""
    return image_to_columns(x, kernel, 1)


def image_to_columns_channels_first(x, kernel, stride):
    """each patch flattened in the order (c, i, j), PyTorch's weight layout, not the (i, j, c) of W.reshape(K, C_out)"""
    (kh, kw), s = kernel, stride
    windows = sliding_window_view(x, (kh, kw), axis=(1, 2))[:, ::s, ::s]       # (n, Ho, Wo, C, kh, kw)
    return windows.reshape(-1, kh * kw * x.shape[3])


def image_to_columns_one_window_short(x, kernel, stride):
    """Ho = (H − kh) // s and Wo = (W − kw) // s, the + 1 forgotten: the last row and column of windows dropped"""
    (kh, kw), s = kernel, stride
    n, height, width, c = x.shape
    ho, wo = (height - kh) // s, (width - kw) // s
    rows = [x[image, s * h:s * h + kh, s * w:s * w + kw, :].ravel()
            for image in range(n) for h in range(ho) for w in range(wo)]
    return np.array(rows).reshape(n * ho * wo, kh * kw * c)


def image_to_columns_transposed_patch(x, kernel, stride):
    """each patch read with its two spatial axes swapped, x[..., j, i, :]: the kernel applied transposed"""
    (kh, kw), s = kernel, stride
    windows = sliding_window_view(x, (kh, kw), axis=(1, 2))[:, ::s, ::s]       # (n, Ho, Wo, C, kh, kw)
    return windows.transpose(0, 1, 2, 5, 4, 3).reshape(-1, kh * kw * x.shape[3])


ANSWERS = {
    "two frames or three": """Two frames are enough to see a velocity: the rod's displacement between
        them is about ω·dt, and its sign gives the direction of the swing. A third frame adds the change
        of that displacement, an acceleration: what gravity and the last torque are doing, which tells a
        swing that is about to turn back from one that is not. With a stack of 1 the critic would have to
        give the same value to states that need opposite torques. DrQ-v2 stacks 3 (so does tinyrl's
        default); the Atari DQN stacked 4.""",
    "what the shift hides": """Absolute pixel positions. Without the shift, a regressor can tie each
        training frame's target to exactly which pixels are dark, which with 24 frames is enough to fit
        them perfectly and still say little about a frame in between. With each image moved by up to two
        pixels, the same pivot and rod show up at 25 places, so what stays true of a target is the rod's
        direction relative to its pivot: the feature that carries over to new frames. The critic in DrQ
        faces the same choice with a small replay buffer early in training.""",
    "why detach the actor": """The actor's loss −Q(h, μ(h)) asks for features in which the critic's
        current estimate looks large, whatever the true value; letting that move ξ drags the features
        the critic relies on along with a moving target. SAC-AE (Yarats et al. 2019, arXiv:1910.01741)
        measured that passing the actor's gradient into a shared encoder made learning worse, and
        DrQ-v2 trains the encoder through the critic alone. The TD error is the signal tied to the
        environment's rewards: it says which parts of the image matter for the value of an action.""",
    "what a frame must show": """Readable from the stack: the hull's angle and its angular velocity (the
        hull's tilt and how it changes across the frames), the four joint angles and their speeds (the
        legs' segments), and the two leg contacts (a foot on the ground line). Not readable at all: the
        ten lidar distances (drawn on only some renders, and the ground ahead is outside the crop).
        Barely readable: the hull's horizontal and vertical velocity. The camera follows the hull, so the
        walker stays put in the frame; the crop's sky never changes, and the only thing that moves with
        the walk is the ground's bumpy edge, a few gray levels in one or two rows (3.65 between frames 2
        env steps apart, measured by results/frame_motion.py). The reward is mostly forward speed, so the
        critic has to infer from the legs the one thing it is paid for. What puts motion back into the
        pixels: frames further apart in time — an action repeat (6.61 gray levels at 4 env steps apart;
        with a repeat of 2 the preset walks) or a longer stack — or the clouds kept in the crop (they
        move at half the ground's speed), or larger frames, where a bump is more than a pixel.""",
}
