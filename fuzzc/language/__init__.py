"""The language: `.fz` text in, a checked IR (`FuzzySystem`) and located diagnostics out.

grammar.lark + lexer + rule_scanner + parser turn text into the IR (syntax_errors words Lark's
errors for a rule author); check reports semantic errors and lint warnings; printer writes the
IR back as canonical text; formula parses fuzzylite `Function` formulas; operators and support
are the names and numeric helpers the others share. Imports only the shared vocabulary (never
torch).
"""
