"""The questionnaire: the 7-point scale enforced with clear errors, CSV import all-or-nothing, no silent overwrite."""

import pytest

from services.experiments.questionnaire import (
    Answer,
    QuestionnaireError,
    parse_answers,
    parse_score,
    prompt_answers,
    read_answers,
    record_answers,
    study_answers,
)


@pytest.mark.parametrize(("text", "value"), [("3", 3), ("+2", 2), (" -1 ", -1), ("0", 0), (-3, -3)])
def test_scores_on_the_scale(text, value):
    assert parse_score(text, "interest") == value


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("4", "4 is outside the 7-point scale"),
        ("-4", "-4 is outside"),
        ("2.5", "'2.5' is not a whole number"),
        ("", "no answer given"),
        (None, "no answer given"),
        ("very", "'very' is not"),
    ],
)
def test_scores_off_the_scale_are_named(text, message):
    with pytest.raises(QuestionnaireError, match=message):
        parse_score(text, "interest")


def test_csv_with_part_or_algorithm_columns():
    answers = parse_answers("participant,part,interest,boredom_hardness\nP01,A,2,1\nP01,b,-1,-3\n")
    assert answers == [Answer("P01", "A", "frac", 2, 1), Answer("P01", "B", "q", -1, -3)]
    answers = parse_answers("participant,algorithm,interest,boredom_hardness\r\nS02,frac,+3,0\r\n\r\nS02,Q,0,0\r\n")
    assert [(a.part, a.algorithm) for a in answers] == [("A", "frac"), ("B", "q")]


def test_csv_faults_are_all_named_by_line():
    text = (
        "participant,part,algorithm,interest,boredom_hardness\n"
        "P01,A,frac,2,1\n"
        "P01,A,frac,2,1\n"  # repeat
        "P02,A,q,1,1\n"  # disagrees
        "P03,C,,1,1\n"  # no such part
        "P04,B,q,7,1\n"  # off the scale
        "bad id!,A,frac,1,1\n"
        "P05,B,q,1\n"
    )  # missing answer
    with pytest.raises(QuestionnaireError) as error:
        parse_answers(text, source="answers.csv")
    lines = str(error.value).splitlines()
    assert lines == [
        "answers.csv:3: P01 part A repeats line 2",
        "answers.csv:4: part A is frac, not q",
        "answers.csv:5: part 'C' is not one of ['A', 'B']",
        "answers.csv:6: P04 part B interest: 7 is outside the 7-point scale -3..+3",
        "answers.csv:7: participant id 'bad id!' must be 1-32 letters, digits, '-' or '_' (e.g. P03)",
        "answers.csv:8: P05 part B boredom_hardness: no answer given (a whole number -3..+3)",
    ]


def test_csv_header_must_name_the_columns():
    with pytest.raises(QuestionnaireError, match="lacks boredom_hardness, part or algorithm"):
        parse_answers("participant,interest\nP01,2\n", source="x.csv")


def test_recording_keeps_what_is_there(tmp_path):
    record_answers(tmp_path, [Answer("P01", "A", "frac", 2, 1), Answer("P01", "B", "q", 0, -1)])
    before = (tmp_path / "questionnaire.csv").read_bytes()
    with pytest.raises(QuestionnaireError, match="P01 part A are already recorded; pass --replace"):
        record_answers(tmp_path, [Answer("P01", "A", "frac", -2, 1)])
    assert (tmp_path / "questionnaire.csv").read_bytes() == before
    record_answers(tmp_path, [Answer("P01", "A", "frac", 2, 1)])  # the same answer again is fine
    record_answers(tmp_path, [Answer("P01", "A", "frac", -2, 1)], replace=True)
    record_answers(tmp_path, [Answer("P02", "B", "q", 3, 3)])
    assert [(a.participant, a.part, a.interest) for a in study_answers(tmp_path)] == [
        ("P01", "A", -2),
        ("P01", "B", 0),
        ("P02", "B", 3),
    ]
    assert read_answers(tmp_path / "questionnaire.csv") == study_answers(tmp_path)
    assert list(tmp_path.glob(".*tmp")) == []


def test_prompt_asks_again_after_a_bad_answer():
    replies = iter(["5", "2", "+1", "x", "-1", "0"])
    said = []
    answers = prompt_answers("P07", ask=lambda prompt: next(replies), say=said.append)
    assert answers == [Answer("P07", "A", "frac", 2, 1), Answer("P07", "B", "q", -1, 0)]
    assert "  interest: 5 is outside the 7-point scale -3..+3; please answer again" in said
    assert any("+3 very interested" in line and "-3 not interested at all" in line for line in said)


def test_prompt_without_input_says_how_to_answer_later():
    def closed(prompt):
        raise EOFError

    with pytest.raises(QuestionnaireError, match="manami experiment answer P07"):
        prompt_answers("P07", ask=closed, say=lambda line: None)
