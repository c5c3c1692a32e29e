"""Readers for the files researchers bring to ``mhri-replay record import``.

One module a kind of input: participants, transcripts, annotations, video, audio.
Each reader returns plain records with the file and line they came from and adds
what is wrong with the file to a shared ``Problems`` list instead of stopping at
the first fault, so that one run reports every problem of every input.
"""
