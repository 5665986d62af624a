"""C code generation for the controller side of a scenario (issue 16).

* :mod:`dtctl.codegen.cprint`: the case's model functions printed as C99 (sympy's C printer after CSE);
* :mod:`dtctl.codegen.transpile`: the restricted step style (Python AST) to C99;
* :mod:`dtctl.codegen.steps`: the controller's step functions in that style;
* :mod:`dtctl.codegen.generate`: header, source, harness and Makefile of a scenario;
* :mod:`dtctl.codegen.build`: the system compiler and ctypes;
* :mod:`dtctl.codegen.sil`: the ``c`` engine, the compiled controller against dtctl's plants.
"""
