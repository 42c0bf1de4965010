import pickle

from corri2p.errors import InputError


def test_input_error_names_file_and_problem_and_pickles():
    e = InputError("a/b.bin", "truncated scan")
    assert str(e) == "a/b.bin: truncated scan"
    back = pickle.loads(pickle.dumps(e))  # crosses process pools (prep workers, bench jobs)
    assert isinstance(back, InputError)
    assert (back.path, back.problem, str(back)) == (e.path, e.problem, str(e))
