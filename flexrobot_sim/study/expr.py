"""A tiny, safe expression language for study constraints (no eval of user text).

Grammar (Python-like precedence)::

    expr  := or ;  or := and ("or" and)* ;  and := not ("and" not)* ;  not := "not" not | cmp
    cmp   := sum (("<" | "<=" | ">" | ">=" | "==" | "!=") sum)*      # chained like Python
    sum   := term (("+" | "-") term)* ;  term := unary (("*" | "/") unary)*
    unary := ("-" | "+") unary | power ;  power := atom ("**" unary)?
    atom  := NUMBER | STRING | NAME | "true" | "false" | FUNC "(" expr ("," expr)* ")" | "(" expr ")"

NAME is a robot dotted key such as ``links.2.section.t`` (segments may be integers); FUNC is
one of abs, min, max, sqrt. Values are SI numbers or strings, as in the study file.
"""

import math
import operator
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from flexrobot_common.errors import UserError

_TOKEN = re.compile(
    r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)"
    r"|(?P<name>[A-Za-z_]\w*(?:\.\w+)*)"
    r"|(?P<str>'[^']*'|\"[^\"]*\")"
    r"|(?P<op><=|>=|==|!=|\*\*|[<>+\-*/(),]))"
)
_CMP = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge,
        "==": operator.eq, "!=": operator.ne}
_ARITH = {"+": operator.add, "-": operator.sub, "*": operator.mul, "/": operator.truediv,
          "**": operator.pow}
_FUNCS = {"abs": (abs, 1, 1), "min": (min, 1, 99), "max": (max, 1, 99), "sqrt": (math.sqrt, 1, 1)}
_KEYWORDS = {"and", "or", "not", "true", "false"}

Env = Mapping[str, object]


@dataclass(frozen=True)
class Expression:
    """A parsed constraint: ``names`` it reads, ``text`` as written; call it with an env."""

    text: str
    names: frozenset[str]
    _fn: Callable[[Env], object]

    def __call__(self, env: Env) -> object:
        try:
            return self._fn(env)
        except KeyError as exc:
            raise UserError(f"constraint {self.text!r} reads {exc.args[0]!r}, which has no value") from None
        except (TypeError, ZeroDivisionError, ValueError, OverflowError) as exc:
            raise UserError(f"constraint {self.text!r} cannot be evaluated: {exc}") from None


def _tokenize(text: str) -> list[tuple[str, str]]:
    tokens, pos = [], 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            raise UserError(f"constraint {text!r}: unexpected character {text[pos:].strip()[0]!r}")
        kind = m.lastgroup
        tokens.append((kind, m.group(kind)))
        pos = m.end()
    tokens.append(("end", ""))
    return tokens


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.tokens = _tokenize(text)
        self.i = 0
        self.names: set[str] = set()

    def peek(self) -> tuple[str, str]:
        return self.tokens[self.i]

    def take(self, value: str | None = None) -> tuple[str, str]:
        tok = self.tokens[self.i]
        if value is not None and tok[1] != value:
            found = tok[1] or "end of expression"
            raise UserError(f"constraint {self.text!r}: expected {value!r}, found {found!r}")
        self.i += 1
        return tok

    def at(self, *values: str) -> bool:
        kind, val = self.peek()
        return kind in ("op", "name") and val in values

    def parse(self) -> Callable[[Env], object]:
        fn = self.or_()
        if self.peek()[0] != "end":
            raise UserError(f"constraint {self.text!r}: unexpected {self.peek()[1]!r}")
        return fn

    def _joined(self, word: str, operand, combine):
        """operand (word operand)*: one operand as it is, more combined by any/all (short-circuit)."""
        parts = [operand()]
        while self.at(word):
            self.take()
            parts.append(operand())
        return parts[0] if len(parts) == 1 else (lambda env: combine(bool(p(env)) for p in parts))

    def or_(self):
        return self._joined("or", self.and_, any)

    def and_(self):
        return self._joined("and", self.not_, all)

    def not_(self):
        if self.at("not"):
            self.take()
            inner = self.not_()
            return lambda env: not inner(env)
        return self.cmp()

    def cmp(self):
        first = self.sum_()
        ops, rest = [], []
        while self.peek()[0] == "op" and self.peek()[1] in _CMP:
            ops.append(_CMP[self.take()[1]])
            rest.append(self.sum_())
        if not ops:
            return first

        def chained(env):
            left = first(env)
            for op, right_fn in zip(ops, rest, strict=True):
                right = right_fn(env)
                if not op(left, right):
                    return False
                left = right
            return True

        return chained

    def _binary(self, sub, symbols):
        left = sub()
        while self.peek()[0] == "op" and self.peek()[1] in symbols:
            op = _ARITH[self.take()[1]]
            right = sub()
            left = (lambda a, b, o: lambda env: o(a(env), b(env)))(left, right, op)
        return left

    def sum_(self):
        return self._binary(self.term, ("+", "-"))

    def term(self):
        return self._binary(self.unary, ("*", "/"))

    def unary(self):
        if self.peek() in (("op", "-"), ("op", "+")):
            sign = self.take()[1]
            inner = self.unary()
            return (lambda env: -inner(env)) if sign == "-" else inner
        return self.power()

    def power(self):
        base = self.atom()
        if self.peek() == ("op", "**"):
            self.take()
            exponent = self.unary()
            return lambda env: base(env) ** exponent(env)
        return base

    def atom(self):
        kind, val = self.take()
        if kind == "num":
            number = float(val)
            return lambda env: number
        if kind == "str":
            string = val[1:-1]
            return lambda env: string
        if kind == "op" and val == "(":
            inner = self.or_()
            self.take(")")
            return inner
        if kind == "name" and val in ("true", "false"):
            flag = val == "true"
            return lambda env: flag
        if kind == "name" and val in _FUNCS and self.peek() == ("op", "("):
            func, lo, hi = _FUNCS[val]
            self.take("(")
            args = [self.or_()]
            while self.peek() == ("op", ","):
                self.take()
                args.append(self.or_())
            self.take(")")
            if not lo <= len(args) <= hi:
                raise UserError(f"constraint {self.text!r}: {val}() takes {lo}..{hi} arguments")
            if func in (min, max):
                return lambda env: func(a(env) for a in args)
            return lambda env: func(*(a(env) for a in args))
        if kind == "name" and val not in _KEYWORDS:
            self.names.add(val)
            return lambda env: env[val]
        raise UserError(f"constraint {self.text!r}: unexpected {val or 'end of expression'!r}")


def parse_expression(text: str, known_names: set[str] | None = None) -> Expression:
    """Parse ``text``; with ``known_names``, every name it reads must be one of them."""
    if not isinstance(text, str) or not text.strip():
        raise UserError(f"constraint must be a non-empty string, got {text!r}")
    parser = _Parser(text)
    fn = parser.parse()
    if known_names is not None:
        unknown = sorted(parser.names - set(known_names))
        if unknown:
            raise UserError(f"constraint {text!r} reads {unknown[0]!r}, which is neither a study "
                            f"parameter nor a key under 'set'")
    return Expression(text=text, names=frozenset(parser.names), _fn=fn)
