"""Relative comparison of nested results (dicts, lists, numbers, strings, None) for the tests."""


def close(a, b, tol):
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, dict):
        return set(a) == set(b) and all(close(a[k], b[k], tol) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(close(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, str):
        return a == b
    return abs(a - b) <= tol * max(abs(a), abs(b), 1e-12)
