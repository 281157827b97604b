"""The authors' own formulas, from their LTLf2BT repository (github.com/aadeshnpn/LTLf2BT at
commit 81d1e6f6dff7499707dc505de17086622b9f36a9, the paper's published code), each with the
file and line it comes from. They are written in flloat's infix syntax (the authors parse
them with ``flloat.parser.ltlf.LTLfParser``).

``TASKS``: the seven distinct PPA tasks. ``MISSIONS``: the seven missions the authors
build from them and check traces against (the expanded ``long_mission`` / ``mission_ppa``
strings, put together exactly as their code does). ``STRINGS``: every string literal of the
repository that flloat parses as LTLf (98 occurrences, 67 distinct) — the differential test
reads each with ltlfbt and flloat and compares them on random traces.
"""

from __future__ import annotations

REPO = "aadeshnpn/LTLf2BT"
COMMIT = "81d1e6f6dff7499707dc505de17086622b9f36a9"

# name, formula as written, where it is written
TASKS: list[tuple[str, str, str]] = [
    ("ppatask1", "G(gc1) & (poc1 | (prc1 & (tc1 U ((poc1) & G(gc1)))))", "ppamission.py:429"),
    ("ppatask2", "G(gc2) & (poc2 | (prc2 & (tc2 U ((poc2) & G(gc2)))))", "ppamission.py:430"),
    ("ppatask", "G(c) & (a | (b & (d U ((a) & G(c)))))", "ppatask.py:388"),
    ("formula_one", "(G (d) & b) | ((G(d) & a) & (c U (b & G(d))))", "revisednodes.py:546"),
    ("formula_two", "(G (y) & v) | ((G(y) & w) & (x U (v & G(y))))", "revisednodes.py:547"),
    ("chess_task", "(G (t) & c) | ((G(t) & p) & (a U (c & G(t))))", "test_ppatask_mission.py:287"),
    ("home_task", "(G (t) & h) | ((G(t) & c) & (a U (h & G(t))))", "test_ppatask_mission.py:290"),
]
_T = {name: text for name, text, _ in TASKS}

# name, formula (built as the authors' code builds it), where, the authors' abstract mission
MISSIONS: list[tuple[str, str, str, str]] = [
    ("run_experiment_until", "(" + _T["ppatask1"] + ") U (" + _T["ppatask2"] + ")", "ppamission.py:434", "((k) U (l))"),
    ("run_experiment_finally", "F(" + _T["ppatask1"] + ")", "ppamission.py:490", "(F(k))"),
    ("run_experiment_and", "(" + _T["ppatask1"] + ") & (" + _T["ppatask2"] + ")", "ppamission.py:540", "((k) & (l))"),
    ("run_experiment_or", "(" + _T["ppatask1"] + ") | (" + _T["ppatask2"] + ")", "ppamission.py:592", "((k) | (l))"),
    ("test_mission_until", "(" + _T["formula_one"] + ") U (" + _T["formula_two"] + ")", "revisednodes.py:552", "b U v"),
    ("test_mission_finally_until", "(" + _T["formula_one"] + ") U (F(" + _T["formula_two"] + "))", "revisednodes.py:655",
     "b U (F(v))"),
    ("mission", "(F(" + _T["chess_task"] + ")) U (F(" + _T["home_task"] + "))", "test_ppatask_mission.py:293",
     "(F (c)) U (F (h))"),
]

# where, formula: every string literal flloat parses as LTLf
STRINGS: list[tuple[str, str]] = [
    ("cheesefire.py:172", 'G (!s32) & F (s33)'),
    ("cheesehome.py:199", '(F (c)) U (F (h))'),
    ("gbtalgo.py:874", '(t & c) | ((t & s) & ((o) U (c & t)))'),
    ("genBTAdv.py:168", '(G(!t) & c) | (G(!t) & (X (G(!t) U (G(!t) & c))))'),
    ("genBTAdv.py:169", '(G(!t) & c & h) | (G(!t) & (X ((G(!t)) U (G(!t) & c & h))))'),
    ("genBTOr.py:222", '(G(!ct) & c) | (G(!ct) & (X (G(!ct) U (G(!ct) & c))))'),
    ("genBTOr.py:223", '(G(!bt) & b) | (G(!bt) & (X (G(!bt) U (G(!bt) & b))))'),
    ("genBTOr.py:224", '((c | b) & h) | (true & (X ((F(G(!ct) & c) | F(G(!bt) & b)) U ((c|b) & h))))'),
    ("genBTUntil.py:187", '(e & f) | (true & (X ( !f U (e & f) ) ))'),
    ("generativeBT.py:236", '(s33)|(true & (F (true U s33)))'),
    ("generativeBT.py:261", '(s33)|(true & (F (true U s33)))'),
    ("generativeBT.py:282", '(G(!s32) & s33) | (G(!s32) & (X (G(!s32) U (G(!s32) & s33))))'),
    ("learning_mission.py:175", '(F (c)) U (F (h))'),
    ("learning_mission.py:216", '((F(c)) U (F(h)))'),
    ("ltl2bt.py:757", '!a'),
    ("ltl2bt.py:808", 'a & b'),
    ("ltl2bt.py:857", 'X a'),
    ("ltl2bt.py:911", 'G a'),
    ("ltl2bt.py:964", 'F a'),
    ("ltl2bt.py:1023", 'a U b'),
    ("ltl2bt.py:1092", 'a U b'),
    ("ltl2bt.py:1161", '(b) & X(a)'),
    ("ltl2bt.py:1230", '((X a) & (b)) U c'),
    ("ltl2bt.py:1292", '((c & d) U (a & b))'),
    ("ltl2btrevised.py:209", '!a'),
    ("ltl2btrevised.py:222", 'c & d'),
    ("ltl2btrevised.py:260", 'X c'),
    ("ltl2btrevised.py:291", '(X (c & d))'),
    ("ltl2btrevised.py:305", '((X c) & d)'),
    ("ltl2btrevised.py:316", '(X (X c))'),
    ("ltl2btrevised.py:357", 'X (((X c) & d) & (a & (X b)))'),
    ("ltl2btrevised.py:424", 'G a'),
    ("ltl2btrevised.py:466", '(G (c & d))'),
    ("ltl2btrevised.py:519", '(G (c & d)) & (G (a & b))'),
    ("ltl2btrevised.py:586", 'F a'),
    ("ltl2btrevised.py:629", 'F (a & b)'),
    ("ltl2btrevised.py:683", '(F (c & d)) & (F (a & b))'),
    ("ltl2btrevised.py:831", '(a U b)'),
    ("ltl2btrevised.py:893", '((a U b) U c)'),
    ("ltl2btrevised.py:959", '(((X c) & d) U (a & b))'),
    ("ltl2btrevised.py:1026", '(((X c) & d) U ((X a) & b))'),
    ("ltl2btrevised.py:1090", '(a U b)'),
    ("mission.py:13", '((G (g) & o) |( (G (g) & (p)) & ( (G (g) & t) U ((G (g) & o)))))'),
    ("mission.py:31", 'F ((G (g) & o) |( (G (g) & (p)) & ( (G (g) & t) U ((G (g) & o)))))'),
    ("mission.py:71", '((G (g) & o) |( (G (g) & (p)) & ( (G (g) & t) U ((G (g) & o)))))'),
    ("mission.py:72", '((G (h) & n) |( (G (h) & (q)) & ( (G (h) & u) U ((G (h) & n)))))'),
    ("mission.py:129", '((G (g) & o) |( (G (g) & (p)) & ( (G (g) & t) U ((G (g) & o)))))'),
    ("mission.py:130", '((G (h) & n) |( (G (h) & (F(q))) & ( (G (h) & u) U ((G (h) & n)))))'),
    ("mission.py:175", '((G (g) & o) |( (G (g) & (p)) & ( (G (g) & t) U ((G (g) & o)))))'),
    ("mission.py:176", '((G (h) & n) |( (G (h) & (F(q))) & ( (G (h) & u) U ((G (h) & n)))))'),
    ("mission.py:233", '((G (g) & o) |( (G (g) & (p)) & ( (G (g) & t) U ((G (g) & o)))))'),
    ("mission.py:234", '((G (h) & n) |( (G (h) & (F(q))) & ( (G (h) & u) U ((G (h) & n)))))'),
    ("myuntil.py:278", '(a U b)'),
    ("myuntil.py:342", '(a U b)'),
    ("myuntil.py:393", '(a U b)'),
    ("paperuntil.py:147", '(a U b)'),
    ("ppamission.py:429", 'G(gc1) & (poc1 | (prc1 & (tc1 U ((poc1) & G(gc1)))))'),
    ("ppamission.py:430", 'G(gc2) & (poc2 | (prc2 & (tc2 U ((poc2) & G(gc2)))))'),
    ("ppamission.py:431", '((k) U (l))'),
    ("ppamission.py:483", 'G(gc1) & (poc1 | (prc1 & (tc1 U ((poc1) & G(gc1)))))'),
    ("ppamission.py:487", '(F(k))'),
    ("ppamission.py:535", 'G(gc1) & (poc1 | (prc1 & (tc1 U ((poc1) & G(gc1)))))'),
    ("ppamission.py:536", 'G(gc2) & (poc2 | (prc2 & (tc2 U ((poc2) & G(gc2)))))'),
    ("ppamission.py:537", '((k) & (l))'),
    ("ppamission.py:587", 'G(gc1) & (poc1 | (prc1 & (tc1 U ((poc1) & G(gc1)))))'),
    ("ppamission.py:588", 'G(gc2) & (poc2 | (prc2 & (tc2 U ((poc2) & G(gc2)))))'),
    ("ppamission.py:589", '((k) | (l))'),
    ("ppatask.py:388", 'G(c) & (a | (b & (d U ((a) & G(c)))))'),
    ("revisednodes.py:493", '(G (d) & b) | ((G(d) & a) & (c U (b & G(d))))'),
    ("revisednodes.py:546", '(G (d) & b) | ((G(d) & a) & (c U (b & G(d))))'),
    ("revisednodes.py:547", '(G (y) & v) | ((G(y) & w) & (x U (v & G(y))))'),
    ("revisednodes.py:549", 'b U v'),
    ("revisednodes.py:649", '(G (d) & b) | ((G(d) & a) & (c U (b & G(d))))'),
    ("revisednodes.py:650", '(G (y) & v) | ((G(y) & w) & (x U (v & G(y))))'),
    ("revisednodes.py:652", 'b U (F(v))'),
    ("revisednodes.py:729", 'b U v'),
    ("speedtext.py:69", '(G (F d))'),
    ("test_ppatask_mission.py:262", '(G (d) & b) | ((G(d) & a) & (c U (b & G(d))))'),
    ("test_ppatask_mission.py:286", '(F (c)) U (F (h))'),
    ("test_ppatask_mission.py:287", '(G (t) & c) | ((G(t) & p) & (a U (c & G(t))))'),
    ("test_ppatask_mission.py:290", '(G (t) & h) | ((G(t) & c) & (a U (h & G(t))))'),
    ("until.py:226", '(a U b)'),
    ("untilverify.py:29", '(G (!t) & c) | ( (G (!t)) & ( (G (!t)) U ((G (!t) & c))))'),
    ("untilverify.py:30", '(G (!t) & c & h) | ( (G (!t) & F (c)) & ( (G (!t)) U ((G (!t) & c & h))))'),
    ("untilverify.py:66", '(F (p U t))'),
    ("untilverify.py:67", '(G (g) & o) | ( (G (g) & F (p)) & ( (G (g) & t) U ((G (g) & o))))'),
    ("untilverify.py:109", 'F ((G (g) & o) |( (G (g) & (p)) & ( (G (g) & t) U ((G (g) & o)))))'),
    ("untilverify.py:110", 'F s'),
    ("untilverify.py:139", 'X ((G (g) & o) |( (G (g) & (p)) & ( (G (g) & t) U ((G (g) & o)))))'),
    ("untilverify.py:140", 'X s'),
    ("untilverify.py:160", 'o & X t'),
    ("untilverify.py:167", 'F(a & X b)'),
    ("untilverify.py:190", '(b U c)'),
    ("untilverify.py:214", '(!t & s) | ( (!t & !c) & X((!t) U (!t & s)))'),
    ("untilverify.py:215", '(!t & c) | ( (!t & s) & X((!t) U (!t & c)))'),
    ("untilverify.py:249", '(!t & s) | ( (!t & !c) & X((!t) U (!t & s)))'),
    ("untilverify.py:250", '(!t & h) | ( (!t & c) & X((!t) U (!t & h)))'),
    ("untilverify.py:284", ' (F(a) & ((F(b))))'),
]
