"""The cubic Hermite trajectory operator of docs/method.md section 2 (numpy and torch)."""
from policy_server.hermite.grid import KnotGrid, knot_grid
from policy_server.hermite.operator_np import HermiteOperator, hermite_operator
from policy_server.hermite.quantize import dequantize, quantize
from policy_server.hermite.spectrum import Spectrum, spectrum

__all__ = [
    "KnotGrid",
    "knot_grid",
    "HermiteOperator",
    "hermite_operator",
    "quantize",
    "dequantize",
    "Spectrum",
    "spectrum",
]
