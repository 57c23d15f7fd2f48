"""Reading one RS274/NGC line (LinuxCNC's ``interp_read``): comments, words, parameter assignments,
O-words, expressions.

The line is first "closed" as LinuxCNC does (spaces and tabs dropped, letters lowered outside
comments), then read left to right into its *form*: one step per word, assignment or O-word, each
value a constant or a function of the parameters. Running the form gives the :class:`Line`, its
values evaluated against the parameters as they were before the line (assignments on a line take
effect after it is read). A line's form is kept by its text, so a loop or subroutine body is read
once and only evaluated on every pass.

Errors come in LinuxCNC's order: LinuxCNC evaluates while it reads, so a form that meets a
malformed piece of text holds, as its last step, the evaluation of everything read before it (in
the order the evaluating reader computes it: each operand, each reduction as the next operator
is read) and then the reading error.
"""
from __future__ import annotations

import math
import re

from ..errors import GCodeError

# LinuxCNC's RS274NGC_MAX_PARAMETERS: numbered parameters are #1 .. #5601
MAX_PARAMETER = 5601
# brackets and parameter references nested deeper than this are refused (each level is a
# recursion of the reader; real programs nest a few levels)
MAX_EXPRESSION_DEPTH = 100
# forms kept by line text; beyond this many different lines the store starts again (a long
# program of distinct lines gains nothing from it, a loop body is read again once)
MAX_FORMS = 1 << 16
# a carriage return with more of the line after it: the file's lines end with CR only
_INNER_CR = re.compile(r"\r[ \t]*[^\s]")
CR_ONLY_MESSAGE = ("Carriage return (CR) inside the line: the file's lines end with a CR only "
                   "(old Mac line ends); save it with LF or CR LF line ends")

_COMMENT_SPLIT = re.compile(r"(\([^)]*\)?|;.*)")
# ASCII digits only, as LinuxCNC reads them (\d and float() take fullwidth and other digits)
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)")
_INT = re.compile(r"[0-9]+")
_NAME_OP = re.compile(r"[a-z]+")
_WORD_LETTERS = "abcdefghijklmpqrstuvwxyz@^"
# a line (after its line number) of words with plain numbers only, and one such word
_NUMBER_WORDS = re.compile(r"(?:[a-mp-z@^][+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+))*")
_NUMBER_WORD = re.compile(r"([a-mp-z@^])([+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+))")
# letters lowered as LinuxCNC's tolower does: ASCII only (str.lower() makes the Kelvin sign a k)
_ASCII_LOWER = str.maketrans("ABCDEFGHIJKLMNOPQRSTUVWXYZ", "abcdefghijklmnopqrstuvwxyz")


def ascii_lower(text: str) -> str:
    return text.lower() if text.isascii() else text.translate(_ASCII_LOWER)


def bad_character(c: str) -> str:
    """LinuxCNC's message for a character no word can start with, the character made visible as
    rs274 shows it (a control character in octal: '\\001'); beyond ASCII its code point too."""
    o = ord(c)
    if 0x20 < o < 0x7f:
        shown = f"'{c}'"
    elif o < 0x80:
        shown = f"'\\{o:03o}'"
    elif c.isprintable():
        shown = f"'{c}' (U+{o:04X})"
    else:
        shown = f"U+{o:04X}"
    return f"Bad character {shown} used"

# binary operators by precedence, as in LinuxCNC's interp_read.cc (higher binds tighter)
_BINARY = {
    "**": 6, "*": 5, "/": 5, "mod": 5, "+": 4, "-": 4,
    "eq": 3, "ne": 3, "gt": 3, "ge": 3, "lt": 3, "le": 3,
    "and": 2, "or": 2, "xor": 2,
}
_WORD_OPS = ("mod", "eq", "ne", "gt", "ge", "lt", "le", "and", "or", "xor")
_UNARY = ("abs", "acos", "asin", "atan", "cos", "exp", "fix", "fup", "ln", "round", "sin",
          "sqrt", "tan", "exists")

O_KEYWORDS = ("sub", "endsub", "call", "return", "if", "elseif", "else", "endif", "while",
              "endwhile", "do", "repeat", "endrepeat", "break", "continue")


class Line:
    """What one line says, values already evaluated (mm conversion happens later)."""
    __slots__ = ("words", "gcodes", "mcodes", "assignments", "comments", "oword", "block_delete",
                 "text")

    def __init__(self):
        self.words: dict[str, float] = {}
        self.gcodes: list[int] = []      # G numbers times 10 (G61.1 -> 611)
        self.mcodes: list[int] = []
        self.assignments: list[tuple] = []   # (key, value); key int or lowercase name str
        self.comments: list[str] = []
        self.oword = None   # (label, keyword, [args]) ; label int or str
        self.block_delete = False
        self.text = ""


class _Unreadable(Exception):
    """Text the reader cannot read, at ``col`` of the closed line; ``before``: the values read
    before it that are not constants (evaluated first when the line runs, as LinuxCNC would)."""

    def __init__(self, message: str, col: int | None = None):
        super().__init__(message)
        self.message = message
        self.col = col
        self.before: list = []


def _is_const(v) -> bool:
    return not callable(v)


def _evaluator(v):
    """A value of a form as a function of nothing (constants wrapped)."""
    return v if callable(v) else (lambda: v)


# what a form's items are: (kind, a, v), v a constant or a function of the parameters
_WORD, _GCODE, _MCODE, _ASSIGN, _OWORD, _FAIL = range(6)


class _Form:
    """A line's reading: what does not depend on parameters, and the items (words, codes,
    assignments, O-word, a reading error) to evaluate into a fresh :class:`Line`, in reading
    order. A line of constants only is kept as its result (``const``), copied on every run."""
    __slots__ = ("comments", "block_delete", "items", "const")

    def __init__(self):
        self.comments: list[str] = []
        self.block_delete = False
        self.items: list[tuple] = []
        self.const: tuple | None = None   # (words, gcodes, mcodes, assignments, oword)


class LineReader:
    """Parses lines; ``params`` is the interpreter's parameter store (get_number/get_named)."""

    def __init__(self, params, filename: str):
        self.params = params
        self.filename = filename
        self.lineno = 0
        self.raw = ""
        self.depth = 0          # nesting of expressions and parameter references
        self.forms: dict[str, _Form] = {}
        self.seen: set[str] = set()        # lines read once (no form kept)

    def error(self, message: str, col: int | None = None):
        return GCodeError(message, file=self.filename, line=self.lineno,
                          column=None if col is None else self._raw_column(col))

    def _raw_column(self, closed_index: int) -> int | None:
        """1-based column in the source line of a character of the closed line."""
        raw = self.raw
        k = 0
        depth = False
        for j, ch in enumerate(raw):
            if depth:
                depth = ch != ")"
                continue
            if ch == "(":
                depth = True
                continue
            if ch == ";":
                break
            if ch in " \t\r":
                continue
            if k == closed_index:
                return j + 1
            k += 1
        return len(raw) + 1 if raw else None

    # -- entry ----------------------------------------------------------------------------
    def read(self, raw: str, lineno: int) -> Line:
        self.lineno = lineno
        self.raw = raw
        form = self.forms.get(raw)
        if form is None:
            form = self._form(raw)
            if raw in self.seen:
                # read a second time (a loop, a call): kept, with its result if constant
                if len(self.forms) >= MAX_FORMS:
                    self.forms.clear()
                self.forms[raw] = form
                form.const = self._constant_result(form)
            else:
                if len(self.seen) >= MAX_FORMS:
                    self.seen.clear()
                self.seen.add(raw)
        line = Line()
        line.text = raw
        if form.comments:
            line.comments = list(form.comments)
        line.block_delete = form.block_delete
        if form.const is not None:
            words, gcodes, mcodes, assignments, oword = form.const
            line.words = dict(words)
            line.gcodes = list(gcodes)
            line.mcodes = list(mcodes)
            line.assignments = list(assignments)
            if oword is not None:
                line.oword = (oword[0], oword[1], list(oword[2]))
        else:
            self._evaluate(form.items, line)
        return line

    def _evaluate(self, items, line: Line) -> None:
        for kind, a, v in items:
            if kind == _WORD:
                line.words[a] = v() if callable(v) else v
            elif kind == _GCODE or kind == _MCODE:
                if callable(v):
                    v = v()
                code = a if a is not None else self._code("g" if kind == _GCODE else "m", v)
                (line.gcodes if kind == _GCODE else line.mcodes).append(code)
            elif kind == _ASSIGN:
                key = a() if callable(a) else a         # the key is read before the value
                line.assignments.append((key, v() if callable(v) else v))
            elif kind == _OWORD:
                kw, args = v
                label = a() if callable(a) else a
                line.oword = (label, kw, [f() if callable(f) else f for f in args])
            else:       # _FAIL: what was read before the unreadable text, then its error
                for f in a.before:
                    if callable(f):
                        f()
                raise self.error(a.message, a.col)

    def _form(self, raw: str) -> _Form:
        form = _Form()
        self.depth = 0
        try:
            self._read_line(raw, form)
        except _Unreadable as e:
            form.items.append((_FAIL, e, None))
        return form

    def _constant_result(self, form: _Form) -> tuple | None:
        """The line's result if it depends on nothing (constants only, no error)."""
        for kind, a, v in form.items:
            if kind == _FAIL or callable(v) or callable(a) or (kind in (_GCODE, _MCODE) and a is None) \
                    or (kind == _OWORD and any(map(callable, v[1]))):
                return None
        line = Line()
        self._evaluate(form.items, line)
        return line.words, line.gcodes, line.mcodes, line.assignments, line.oword

    def _read_line(self, raw: str, form: _Form) -> None:
        if "\r" in raw and _INNER_CR.search(raw):
            raise _Unreadable(CR_ONLY_MESSAGE)
        # most lines have no comment: nothing to split
        parts = _COMMENT_SPLIT.split(raw) if ("(" in raw or ";" in raw or ")" in raw) else [raw]
        closed = []
        for k, part in enumerate(parts):
            if k % 2:
                if part.startswith("("):
                    if not part.endswith(")"):
                        raise _Unreadable("Unclosed comment found")
                    body = part[1:-1]
                    if "(" in body:
                        raise _Unreadable("Nested comment found")
                    form.comments.append(body)
                else:
                    form.comments.append(part[1:])
            else:
                if ")" in part:
                    raise _Unreadable("Unopened comment found" if "(" not in part
                                      else "Nested comment found")
                closed.append(part)
        s = ascii_lower("".join(closed).replace(" ", "").replace("\t", "").replace("\r", ""))
        self.s = s
        i = 0
        n = len(s)
        if i < n and s[i] == "/":
            form.block_delete = True
            i += 1
        if i < n and s[i] == "n":
            m = _NUMBER.match(s, i + 1)
            if not m or m.group(0)[0] in "+-":
                raise _Unreadable("Bad format line number", i)
            i = m.end()
        if i < n and s[i] == "o":
            self._read_oword(form, i + 1)
            return
        items = form.items
        letters = set()
        if _NUMBER_WORDS.fullmatch(s, i):
            # words of plain numbers only (most lines): read at once
            for c, number in _NUMBER_WORD.findall(s, i):
                self._add_word(items, letters, c, float(number))
            return
        while i < n:
            c = s[i]
            if c == "#":
                i = self._read_assignment(items, i)
                continue
            if not ("a" <= c <= "z" or c in "@^"):
                raise _Unreadable(bad_character(c), i)
            if c == "n":
                raise _Unreadable("Line number N not at start of line", i)
            if c not in _WORD_LETTERS:
                raise _Unreadable(f"Unknown word starting with {c}", i)
            # (unreadable text from here on: ``_form`` ends the items with its error)
            value, i = self.real_value(i + 1)
            self._add_word(items, letters, c, value)

    def _add_word(self, items: list, letters: set, c: str, value) -> None:
        if c in "gm":
            code = None
            if _is_const(value):
                try:
                    code = self._code(c, value)
                except GCodeError:
                    pass        # raised when the line runs, after what comes before it
            items.append((_GCODE if c == "g" else _MCODE, code, value))
            return
        if c in letters:
            # (after the word's value, as LinuxCNC reads it)
            e = _Unreadable(f"Multiple {c.upper()} words on one line")
            e.before.append(value)
            raise e
        letters.add(c)
        items.append((_WORD, c, value))

    def _code(self, c: str, value: float) -> int:
        """A G (times 10) or M code from its word's value."""
        if c == "g":
            code = round(value * 10)
            if abs(value * 10 - code) > 1e-6:
                raise self.error(f"Unknown g code used: G{value:g}")
            return code
        code = round(value)
        if abs(value - code) > 1e-6 or code < 0:
            raise self.error(f"Unknown m code used: M{value:g}")
        return code

    # -- pieces ---------------------------------------------------------------------------
    def _read_oword(self, form: _Form, i: int):
        s = self.s
        if i < len(s) and s[i] == "<":
            j = s.find(">", i)
            if j < 0:
                raise _Unreadable("Named parameter not terminated", i)
            label = s[i + 1:j]
            i = j + 1
        elif i < len(s) and s[i] in "[#":
            v, i = self.real_value(i)
            label = int(round(v)) if _is_const(v) else (lambda v=v: int(round(v())))
        else:
            m = _INT.match(s, i)
            if not m:
                raise _Unreadable("Bad o-word number", i)
            label = int(m.group(0))
            i = m.end()
        m = _NAME_OP.match(s, i)
        if not m or m.group(0) not in O_KEYWORDS:
            if i >= len(s):
                # a bare "O1000" line opens a Fanuc-style (M98) program block
                kw, args = "fanuc", []
            else:
                e = _Unreadable("Unknown word where unary operation could be", i)
                e.before.append(label)
                raise e
        else:
            kw = m.group(0)
            i = m.end()
            args = []
            if kw in ("call", "if", "elseif", "while", "return", "endsub", "repeat"):
                while i < len(self.s) and self.s[i] == "[":
                    try:
                        v, i = self.expression(i)
                    except _Unreadable as e:
                        e.before[:0] = [label] + args
                        raise
                    args.append(v)
            if i < len(self.s) or (kw in ("if", "elseif", "while", "repeat") and not args):
                e = _Unreadable(f"Unexpected text after o-word '{kw}': {self.s[i:]}", i)
                if i >= len(self.s):
                    e = _Unreadable(f"Left bracket missing after '{kw}'")
                e.before[:0] = [label] + args
                raise e
        form.items.append((_OWORD, label, (kw, args)))

    def _read_assignment(self, items: list, i: int) -> int:
        key, i = self._param_ref(i + 1)
        if i >= len(self.s) or self.s[i] != "=":
            e = _Unreadable("Equal sign missing in parameter setting", i)
            e.before.append(key)
            raise e
        try:
            value, i = self.real_value(i + 1)
        except _Unreadable as e:
            e.before.insert(0, key)
            raise
        items.append((_ASSIGN, key, value))
        return i

    def _param_ref(self, i: int, check_range: bool = True):
        """After '#': the parameter key (int or name, or a function giving it) and the new
        index."""
        s = self.s
        if i < len(s) and s[i] == "<":
            j = s.find(">", i)
            if j < 0:
                raise _Unreadable("Named parameter not terminated", i)
            name = s[i + 1:j]
            if not name:
                raise _Unreadable("Named parameter not terminated", i)
            return name, j + 1
        if i >= len(s):
            raise _Unreadable("bad number format (conversion failed) parsing ''", i)
        self._nest(i)
        try:
            v, i = self.real_value(i)
        finally:
            self.depth -= 1
        end = i

        def key_of(v):
            k = int(round(v))
            if abs(v - k) > 1e-6:
                raise self.error("Parameter number not integer", end)
            if check_range and (k < 1 or k > MAX_PARAMETER):
                raise self.error("Parameter number out of range", end)
            return k
        if _is_const(v):
            try:
                return key_of(v), i
            except GCodeError:
                pass
        f = _evaluator(v)
        return (lambda: key_of(f())), i

    def real_value(self, i: int):
        """The value at s[i]: a constant, or a function of the parameters; and the new index."""
        s = self.s
        if i >= len(s):
            raise _Unreadable("bad number format (conversion failed) parsing ''", i)
        c = s[i]
        if c == "[":
            return self.expression(i)
        if c == "#":
            key, i = self._param_ref(i + 1)
            get, reader = self.params.get, self
            if _is_const(key):
                return (lambda: get(key, reader)), i
            return (lambda: get(key(), reader)), i
        if "a" <= c <= "z":
            return self._unary(i)
        if c in "+-" and i + 1 < len(s) and s[i + 1] in "[#abcdefghijklmnopqrstuvwxyz":
            v, j = self.real_value(i + 1)
            if c == "+":
                return v, j
            return (-v if _is_const(v) else (lambda: -v())), j
        m = _NUMBER.match(s, i)
        if not m:
            end = i
            while end < len(s) and s[end] in "0123456789.+-":
                end += 1
            raise _Unreadable(f"bad number format (conversion failed) parsing '{s[i:end]}'", i)
        return float(m.group(0)), m.end()

    def _unary(self, i: int):
        s = self.s
        m = _NAME_OP.match(s, i)
        name = m.group(0)
        # the longest known operation name that prefixes the letters
        op = None
        for cand in _UNARY:
            if name.startswith(cand) and (op is None or len(cand) > len(op)):
                op = cand
        if op is None:
            raise _Unreadable(f"Unknown word starting with {s[i]}", i)
        i += len(op)
        if i >= len(s) or s[i] != "[":
            raise _Unreadable("Left bracket missing after unary operation name", i)
        if op == "exists":
            return self._exists(i + 1)
        v, i = self.expression(i)
        if op == "atan":
            if i >= len(s) or s[i] != "/" or i + 1 >= len(s) or s[i + 1] != "[":
                e = _Unreadable("Slash missing after first atan argument" if
                                i >= len(s) or s[i] != "/" else
                                "Left bracket missing after slash with atan", i)
                e.before.append(v)
                raise e
            try:
                v2, i = self.expression(i + 1)
            except _Unreadable as e:
                e.before.insert(0, v)
                raise
            if _is_const(v) and _is_const(v2):
                return math.degrees(math.atan2(v, v2)), i
            f1, f2 = _evaluator(v), _evaluator(v2)
            return (lambda: math.degrees(math.atan2(f1(), f2()))), i
        apply = self._apply_unary
        if _is_const(v):
            try:
                return apply(op, v), i
            except GCodeError:
                pass
        f = _evaluator(v)
        return (lambda: apply(op, f())), i

    def _exists(self, i: int):
        s = self.s
        if i >= len(s) or s[i] != "#":
            raise _Unreadable("Expected # reading parameter", i)
        if i + 1 < len(s) and s[i + 1] == "<":
            j = s.find(">", i + 1)
            if j < 0:
                raise _Unreadable("Named parameter not terminated", i)
            name = s[i + 2:j]
            i = j + 1
            if i >= len(s) or s[i] != "]":
                raise _Unreadable("Expected ] reading bracketed parameter", i)
            exists = self.params.exists
            return (lambda: 1.0 if exists(name) else 0.0), i + 1
        key, i = self._param_ref(i + 1, check_range=False)
        if i >= len(s) or s[i] != "]":
            e = _Unreadable("Expected ] reading bracketed parameter", i)
            e.before.append(key)
            raise e
        if _is_const(key):
            return (1.0 if 1 <= key <= MAX_PARAMETER else 0.0), i + 1
        return (lambda: 1.0 if 1 <= key() <= MAX_PARAMETER else 0.0), i + 1

    def _apply_unary(self, op: str, v: float) -> float:
        if op == "abs":
            return abs(v)
        if op == "acos":
            if not -1.0 <= v <= 1.0:
                raise self.error("Argument to acos out of range")
            return math.degrees(math.acos(v))
        if op == "asin":
            if not -1.0 <= v <= 1.0:
                raise self.error("Argument to asin out of range")
            return math.degrees(math.asin(v))
        if op == "cos":
            return math.cos(math.radians(v))
        if op == "sin":
            return math.sin(math.radians(v))
        if op == "tan":
            return math.tan(math.radians(v))
        if op == "exp":
            try:
                return math.exp(v)
            except OverflowError:
                raise self.error("Argument to exp too large") from None
        if op == "fix":
            return float(math.floor(v))
        if op == "fup":
            return float(math.ceil(v))
        if op == "ln":
            if v <= 0.0:
                raise self.error("Zero or negative argument to ln")
            return math.log(v)
        if op == "round":
            return float(math.floor(v + 0.5)) if v >= 0 else -float(math.floor(-v + 0.5))
        if op == "sqrt":
            if v < 0.0:
                raise self.error("Negative argument to sqrt")
            return math.sqrt(v)
        raise self.error(f"Unknown operation {op}")

    def expression(self, i: int):
        """A bracketed expression starting at s[i] == '['; operator precedence as LinuxCNC."""
        self._nest(i)
        try:
            return self._expression(i)
        finally:
            self.depth -= 1

    def _nest(self, i: int) -> None:
        self.depth += 1
        if self.depth > MAX_EXPRESSION_DEPTH:
            raise _Unreadable(f"Expression nested more than {MAX_EXPRESSION_DEPTH} levels deep "
                              "(brackets or parameter references)", i)

    def _expression(self, i: int):
        s = self.s
        assert s[i] == "["
        i += 1
        values = []
        ops = []
        try:
            v, i = self.real_value(i)
            values.append(v)
            while True:
                if i >= len(s):
                    raise _Unreadable("Unclosed expression", i)
                if s[i] == "]":
                    i += 1
                    break
                op, i = self._binary_op(i)
                # reduced as the operator is read, as LinuxCNC evaluates
                while ops and _BINARY[ops[-1]] >= _BINARY[op]:
                    b = values.pop()
                    a = values.pop()
                    values.append(self._binary(ops.pop(), a, b))
                ops.append(op)
                v, i = self.real_value(i)
                values.append(v)
        except _Unreadable as e:
            e.before[:0] = values
            raise
        while ops:
            b = values.pop()
            a = values.pop()
            values.append(self._binary(ops.pop(), a, b))
        return values[0], i

    def _binary(self, op: str, a, b):
        """``a op b``: a constant when both are and it is defined, else a function."""
        apply = self._apply_binary
        if _is_const(a) and _is_const(b):
            try:
                return apply(op, a, b)
            except GCodeError:
                pass
        fa, fb = _evaluator(a), _evaluator(b)
        if _is_const(b):
            return lambda: apply(op, fa(), b)
        return lambda: apply(op, fa(), fb())

    def _binary_op(self, i: int):
        s = self.s
        c = s[i]
        if c == "*":
            if i + 1 < len(s) and s[i + 1] == "*":
                return "**", i + 2
            return "*", i + 1
        if c in "+-/":
            return c, i + 1
        for w in _WORD_OPS:
            if s.startswith(w, i):
                return w, i + len(w)
        raise _Unreadable("Unknown operation", i)

    def _apply_binary(self, op: str, a: float, b: float) -> float:
        if op == "+":
            r = a + b
        elif op == "-":
            r = a - b
        elif op == "*":
            r = a * b
        elif op == "/":
            if b == 0.0:
                raise self.error("Attempt to divide by zero")
            r = a / b
        elif op == "mod":
            if b == 0.0:
                raise self.error("Attempt to divide by zero")
            r = math.fmod(a, b)
            if r < 0.0:
                r += abs(b)
        elif op == "**":
            if a < 0.0 and b != math.floor(b):
                raise self.error("Attempt to raise negative to non-integer power")
            try:
                r = a ** b
            except (OverflowError, ZeroDivisionError):
                raise self.error("Result of exponentiation out of range") from None
        elif op == "eq":
            r = float(a == b)
        elif op == "ne":
            r = float(a != b)
        elif op == "gt":
            r = float(a > b)
        elif op == "ge":
            r = float(a >= b)
        elif op == "lt":
            r = float(a < b)
        elif op == "le":
            r = float(a <= b)
        elif op == "and":
            r = float(a != 0.0 and b != 0.0)
        elif op == "or":
            r = float(a != 0.0 or b != 0.0)
        elif op == "xor":
            r = float((a != 0.0) != (b != 0.0))
        else:  # pragma: no cover - _binary_op only returns known operators
            raise self.error(f"Unknown operation {op}")
        if isinstance(r, complex) or not math.isfinite(r):
            raise self.error("Result of expression is not a finite number")
        return r
