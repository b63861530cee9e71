"""Resource limits of model files and models: what driveobs refuses to read, and why.

A model file can come from anyone. Each limit below stops an input that would otherwise exhaust memory,
hang sympy (``9**9**9`` computed exactly), overflow Python's parser (5,000 nested unary minus) or
overflow a float (a 401-digit parameter) -- with a message that names the file, the line and the limit.
The limits are far above what a drive model needs; they are checked where the text is read
(:mod:`driveobs.modelfile`, :mod:`driveobs.expressions`) and, for models built in code, in
:class:`driveobs.model.Model`.
"""

from __future__ import annotations

#: bytes of a model file
MAX_MODEL_FILE_BYTES = 1_000_000
#: characters of one expression
MAX_EXPRESSION_LENGTH = 20_000
#: characters of all expressions of one model file together
MAX_MODEL_EXPRESSION_TEXT = 200_000
#: operators (``+ - * / **``) in one expression
MAX_OPERATORS = 1_000
#: nesting depth of one expression: parentheses, calls, powers and unary signs (a chain ``a + b - c`` or
#: ``a*b/c`` counts once)
MAX_DEPTH = 100
#: digits of one number literal (in an expression or as a TOML integer)
MAX_LITERAL_DIGITS = 50
#: magnitude of a numeric exponent (``x**100`` is accepted, ``x**101`` and ``9**9**9`` are not)
MAX_EXPONENT = 100
#: bits of the numerator or denominator of an exact constant (``2**4096`` would need more)
MAX_CONSTANT_BITS = 4096
#: largest magnitude of a constant (it must be a finite double)
MAX_CONSTANT_MAGNITUDE = 1e300
#: number of states, inputs, outputs, parameters and derived quantities of a model
MAX_STATES = 100
MAX_INPUTS = 100
MAX_OUTPUTS = 100
MAX_PARAMETERS = 500
MAX_DERIVED = 500
#: nodes of the symbolic expression trees of a model (``f``, ``h`` and derived quantities together)
MAX_MODEL_NODES = 200_000
#: depth of a symbolic expression tree of a model built in code
MAX_SYMBOLIC_DEPTH = 250

__all__ = [
    "MAX_CONSTANT_BITS",
    "MAX_CONSTANT_MAGNITUDE",
    "MAX_DEPTH",
    "MAX_DERIVED",
    "MAX_EXPONENT",
    "MAX_EXPRESSION_LENGTH",
    "MAX_INPUTS",
    "MAX_LITERAL_DIGITS",
    "MAX_MODEL_EXPRESSION_TEXT",
    "MAX_MODEL_FILE_BYTES",
    "MAX_MODEL_NODES",
    "MAX_OPERATORS",
    "MAX_OUTPUTS",
    "MAX_PARAMETERS",
    "MAX_STATES",
    "MAX_SYMBOLIC_DEPTH",
]
