"""Argument checks shared by the loss, the functional interface and the metrics.

Every error names the argument: TypeError for a wrong type or dtype, ValueError for a wrong
shape, device or value.
"""
import numbers

import torch

#: dtypes the loss accepts; float16 and bfloat16 are computed in float32, as the C++ adapter
#: does (adapters/torch/README.md).
FLOAT_DTYPES = (torch.float32, torch.float64, torch.float16, torch.bfloat16)
MASK_DTYPES = (torch.bool, torch.uint8)


def tensor(name, value):
    """`value` must be a torch.Tensor."""
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(value).__name__}")
    return value


def floating(name, value):
    """`value` must be a floating-point tensor of one of FLOAT_DTYPES."""
    tensor(name, value)
    if value.dtype not in FLOAT_DTYPES:
        raise TypeError(f"{name} must be a float32 or float64 tensor, got {value.dtype}")
    return value


def like(name, value, ref_name, ref):
    """`value` must have the shape and the device of `ref`."""
    if value.shape != ref.shape:
        raise ValueError(f"{name} has shape {tuple(value.shape)}, expected "
                         f"{tuple(ref.shape)} (the shape of {ref_name})")
    if value.device != ref.device:
        raise ValueError(f"{name} is on {value.device} but {ref_name} is on {ref.device}")
    return value


def mask(name, value, ref_name, ref):
    """None, or a bool / uint8 tensor of `ref`'s shape and device."""
    if value is None:
        return None
    tensor(name, value)
    if value.dtype not in MASK_DTYPES:
        raise TypeError(f"{name} must be a bool or uint8 tensor, got {value.dtype}")
    return like(name, value, ref_name, ref)


def tensor_list(name, value):
    """A tensor (one scale) or a list / tuple of tensors; returned as a list."""
    if isinstance(value, torch.Tensor):
        return [value]
    if not isinstance(value, (list, tuple)):
        raise TypeError(f"{name} must be a tensor or a list of tensors, got "
                        f"{type(value).__name__}")
    return list(value)


def choice(name, value, allowed):
    """`value` must be one of the strings `allowed`."""
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a str, got {type(value).__name__}")
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(repr(a) for a in allowed)}, "
                         f"got {value!r}")
    return value


def integer(name, value, minimum=None):
    """An int (not a bool) not below `minimum`."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}")
    return int(value)


def real(name, value, positive=False):
    """A finite real number (positive if asked)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}")
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(f"{name} must be finite, got {value}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be positive, got {value}")
    return value


def flag(name, value):
    """A bool."""
    if not isinstance(value, bool):
        raise TypeError(f"{name} must be a bool, got {type(value).__name__}")
    return value
