"""One leg: its problem data, the NLP built in named steps, IPOPT, the starts and the judging.

Data flows ``problem`` -> ``nlp`` (+ ``parameters``, ``bounds``, ``compiled``) ->
``transcription`` (``solver``, ``guesses``) -> ``starts`` -> ``planning`` (``judging``,
``results``).
"""
