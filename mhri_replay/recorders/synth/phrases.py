"""Phrase banks: 15-40 templates an intent, with slots, paraphrases and variants.

Text carries the text-only cues of docs/simulator.md: the dialogue act (the template),
robot-addressing words ("excuse me", "can you", a vocative), hold markers ("and...",
"um", "right?") and mentions of the partner. Human-human turns are often questions
too, so a question mark does not mean "to the robot" (and ASR drops it anyway).
"""

from __future__ import annotations

import re

import numpy as np

SLOTS: dict[str, tuple[str, ...]] = {
    "shop": ("shoe store", "bookstore", "cafe", "pharmacy", "bakery", "toy shop",
             "electronics store", "flower shop", "supermarket", "food court", "bank",
             "post office", "sports shop", "optician", "ramen place", "clothing store"),
    "item": ("sneakers", "a phone charger", "umbrellas", "sunglasses", "a birthday cake",
             "headphones", "a notebook", "coffee beans", "a backpack", "batteries",
             "a raincoat", "green tea", "a picture frame", "socks", "a travel adapter"),
    "floor": ("first", "second", "third", "fourth", "fifth", "basement"),
    "time": ("nine", "ten", "eight", "seven thirty", "nine thirty", "eleven", "six"),
    "place": ("entrance", "escalator", "elevator", "information desk", "fountain",
              "east exit", "parking lot", "station gate"),
}

BANKS: dict[str, tuple[str, ...]] = {
    # --- humans to the robot ------------------------------------------------------------
    "greet_robot": (
        "hello", "hi there", "hello there", "good morning", "good afternoon", "hi",
        "hey hello", "oh hello", "hello nice to meet you", "hi how are you",
        "good evening", "hello hello", "hi nice to meet you", "oh hi there",
        "hello how are you doing", "hi good to see you"),
    "request": (
        "where is the {shop}", "where can I find the {shop}", "is there a {shop} here",
        "how do I get to the {shop}", "which floor is the {shop} on",
        "where can I buy {item}", "do you know where to buy {item}",
        "I'm looking for the {shop}", "what time does the {shop} open",
        "when does the {shop} close", "what's on the {floor} floor",
        "is the {shop} near the {place}", "I need {item} where should I go",
        "which way is the {shop}", "where's the nearest {shop}",
        "do they sell {item} somewhere here", "how far is the {shop}",
        "I want to get {item}", "what floor has the {shop}",
        "is there somewhere to buy {item}"),
    "elaborate": (
        "we mean the one near the {place}", "the big one I think", "we want {item} actually",
        "the one that sells {item}", "it should be on the {floor} floor",
        "the {shop} that opened recently", "she means the {shop}",
        "he wants the {shop} with {item}", "somewhere close to the {place} if possible",
        "the cheap one", "we came from the {place}", "the one we saw last time",
        "a {shop} that's open now", "preferably on this floor", "we only have ten minutes"),
    "increment": (
        "and how long does it take", "and is it open now", "and near the {place}",
        "and the {floor} floor maybe", "or a {shop}", "and do they have {item}",
        "and which way from here", "and is it far", "also {item}", "and by elevator",
        "and is there a {shop} too", "or anywhere with {item}", "and the cheapest one",
        "and after that the {shop}", "and can we walk there"),
    "ack": (
        "okay thanks", "I see", "got it", "okay", "alright thank you", "oh okay",
        "thanks", "understood", "ah I see thanks", "okay great", "perfect", "nice thanks",
        "okay cool", "alright", "mm okay"),
    "followup": (
        "is it far from here", "how long does it take to walk", "which exit is closer",
        "is it open on sundays", "do they have {item}", "is there an elevator",
        "what about the {shop}", "and where is the {shop}", "is it next to the {place}",
        "can we pay by card there", "is the {floor} floor busy", "how late is it open",
        "where are the restrooms", "is there a cheaper place", "which way from the {place}"),
    "thanks": (
        "thank you very much", "thanks a lot", "thank you", "thank you so much",
        "that's very helpful thanks", "great thank you", "thanks for your help",
        "thank you that helps", "thanks robot", "much appreciated", "wonderful thank you",
        "thank you bye", "thanks that's all", "okay thank you very much", "thanks a bunch"),
    "bye_robot": (
        "bye", "goodbye", "see you", "bye bye", "see you later", "bye now", "take care",
        "goodbye and thanks", "see you next time", "okay bye", "bye have a nice day",
        "bye robot", "we're going now bye", "see ya", "good bye then"),
    "casual_question": (
        "what's your name", "what can you do", "how old are you", "are you a robot",
        "do you like your job", "where are you from", "can you dance", "what do you eat",
        "do you have friends", "are you always here", "what's your favorite shop",
        "can you sing a song", "do you get tired", "how tall are you",
        "do you understand japanese", "who made you", "what languages do you speak",
        "do you have a family", "can you see us", "are you smart"),
    # --- between the humans -----------------------------------------------------------------
    "notice": (
        "look a robot", "oh what is that", "hey there's a robot over there",
        "is that a robot", "look at that", "what is this thing", "wow a little robot",
        "have you seen this robot before", "is it moving", "is it looking at us",
        "it's so small", "do you think it talks", "what does it do", "oh it's cute",
        "{partner} look at this", "is that one of those guide robots"),
    "assess": (
        "wow that's amazing", "it's really cute", "I think it's a guide", "let's try it",
        "maybe it can help us", "it looks friendly", "it's looking at you",
        "I've seen one on tv", "it's smaller than I thought", "cool let's talk to it",
        "I guess it works", "should we ask it", "it's kind of cute", "that's so cool",
        "yeah it moved its head", "it's staring at us"),
    "side_question": (
        "the one with {item}", "do you mean the {shop}", "which one", "you need {item}",
        "wasn't it on the {floor} floor", "the {shop} near the {place}",
        "are you sure", "didn't we pass it already", "for your sister", "today",
        "the {shop} or the {shop}", "you wanted {item} right", "is that the one you said",
        "how much time do we have", "do we need it now"),
    "side_answer": (
        "yeah that one", "yes the {shop}", "no the other one", "I think so", "right",
        "yeah for my sister", "yes today", "maybe", "exactly", "yeah I need {item}",
        "not sure", "no we didn't", "yes that's it", "the cheaper one", "mhm"),
    "discuss": (
        "so should we go there first", "do you want to get {item} too", "is that okay with you",
        "shall we go now", "I'm a bit hungry", "let's check the {shop} after",
        "did you hear that", "the {floor} floor right", "that's not far",
        "we have time right", "do you know the way", "I thought it was closer",
        "{partner} what do you want to do", "okay let's do that", "maybe later",
        "what time is it", "let's hurry", "you remember the {place}", "I'm fine with that",
        "should we buy {item} there", "how about you"),
    "about_robot": (
        "it's really smart", "it knew right away", "how does it know that",
        "it's better than a map", "I like this robot", "it talks so politely",
        "its voice is cute", "I wonder who built it", "it's looking at you now",
        "it answers so fast", "it understood us", "do you think it's recording",
        "it moved its hands", "that's impressive", "it's kind of funny",
        "{partner} it's cute right", "I didn't expect that", "it's like a little person"),
    "indirect_need": (
        "I wonder if there's a {shop} around here", "I could use {item}",
        "I'm getting thirsty", "we still need {item}", "I wish I knew where the {shop} is",
        "I hope the {shop} is still open", "there must be a {shop} somewhere",
        "I forgot to buy {item}", "I wonder what time the {shop} closes",
        "my phone is almost dead", "I need to find a restroom",
        "where would they sell {item}", "it would be nice to sit somewhere",
        "I don't know where the {place} is", "is there an {shop} on this floor"),
    "lets_go": (
        "let's go", "okay let's go", "shall we", "come on let's go", "let's head there",
        "alright let's move", "let's go then", "okay we should go", "let's go {partner}",
        "ready", "let's get going", "okay this way", "let's walk", "come on", "off we go"),
    # --- the robot ---------------------------------------------------------------------------
    "robot_greet": (
        "hello welcome to the mall I'm sota how can I help you",
        "hi there I'm sota the guide robot",
        "hello nice to meet you can I help you find something",
        "welcome I'm sota I can tell you where the shops are",
        "good day I'm the guide robot here ask me anything",
        "hello I'm sota are you looking for something",
        "hi I'm sota I know every shop in this mall",
        "hello there I can help you find your way",
        "welcome please ask me about shops and floors",
        "hello I'm sota what are you looking for today",
        "hi would you like some help",
        "hello I'm a guide robot nice to meet you",
        "good to see you I'm sota may I help",
        "welcome to the mall do you need directions",
        "hello hello I'm sota the mall guide"),
    "robot_offer": (
        "how can I help you", "what are you looking for", "may I help you with something",
        "are you looking for a shop", "please ask me anything", "what can I do for you",
        "do you need directions", "I can tell you where things are",
        "is there something you want to find", "how may I help", "nice to meet you too",
        "what brings you here today", "can I help you find something",
        "I know all the shops here just ask", "tell me what you need"),
    "robot_answer": (
        "the {shop} is on the {floor} floor next to the {place}",
        "go straight past the {place} and the {shop} is on your left",
        "you can buy {item} at the {shop} on the {floor} floor",
        "the {shop} opens at {time} and closes at nine",
        "take the escalator to the {floor} floor the {shop} is right there",
        "it's about two minutes from here near the {place}",
        "the {shop} is on this floor turn right at the {place}",
        "yes there is a {shop} on the {floor} floor",
        "the {shop} has {item} it's near the {place}",
        "it's open until {time} today so you have time",
        "walk past the {place} and it will be on the {floor} floor",
        "the nearest {shop} is by the {place}",
        "you will find {item} at the {shop} on the {floor} floor",
        "it takes about five minutes by the escalator",
        "the {shop} is closed today but the one on the {floor} floor is open"),
    "robot_reply": (
        "you're welcome", "my pleasure", "glad I could help", "anytime",
        "you're very welcome", "happy to help", "no problem", "you're welcome enjoy shopping",
        "it's my job", "I'm glad it helps", "of course", "you're welcome take care",
        "any other questions", "let me know if you need more help", "enjoy your day"),
    "robot_takeup": (
        "excuse me there is a {shop} on the {floor} floor",
        "if you need {item} the {shop} near the {place} has them",
        "sorry to interrupt the {shop} is open until {time}",
        "there is a {shop} right next to the {place}",
        "you can find {item} on the {floor} floor",
        "may I help there is a {shop} nearby",
        "the restrooms are next to the {place}",
        "there is a cafe on the {floor} floor where you can sit",
        "you can charge your phone at the {place}",
        "the {shop} closes at {time} today",
        "oh I can help with that the {shop} is by the {place}",
        "I heard you there is a {shop} this way",
        "if you're thirsty the food court is on the {floor} floor",
        "the {place} is straight ahead",
        "the {shop} on the {floor} floor sells {item}"),
    "robot_casual": (
        "my name is sota", "I can guide you around the mall", "I am two years old",
        "yes I am a robot", "I love my job I meet many people", "I was made in japan",
        "I can't dance but I can wave", "I don't eat I run on electricity",
        "all the people here are my friends", "I'm here every day from ten",
        "I like the bookstore best", "la la la I'm not a good singer",
        "robots don't get tired but I do need charging", "I'm about one meter tall",
        "I speak japanese and english", "a team of engineers built me",
        "I can see you with my camera", "I think I'm pretty smart"),
    "robot_reaction": (
        "thank you I'm happy to hear that", "oh you're making me shy", "ha ha thank you",
        "I heard that thank you", "yes I'm looking at you", "thank you you're very kind",
        "I try my best", "I'm not recording don't worry", "that's nice of you to say",
        "thank you I like you too", "I'm a guide robot nice to meet you",
        "yes I can talk", "I'm listening", "I'm glad you like me", "hee hee"),
    "robot_bye": (
        "goodbye have a nice day", "bye enjoy your shopping", "see you again",
        "thank you for visiting bye", "take care goodbye", "bye bye come again",
        "have a great day", "goodbye it was nice talking to you", "see you next time",
        "enjoy your day goodbye", "bye take care", "goodbye and good luck",
        "it was my pleasure bye", "have fun bye", "goodbye see you soon"),
}

ADDRESSING_WORDS = ("excuse me", "hey robot", "sota", "excuse me robot", "hello robot",
                    "can you tell me", "could you tell me", "um excuse me", "robot")
# Robot-addressing words that a human says to the partner: false alarms of that cue.
ADDRESSING_WORDS_OTHER = ("excuse me", "can you tell me", "hey", "could you tell me")
HOLD_MARKERS = ("and", "um", "right", "and uh", "so", "uh", "and also")
FILLERS = ("uh", "um", "like", "you know", "well")
POLITE = ("please", "if you don't mind", "sorry")
_SLOT = re.compile(r"\{(\w+)\}")


def fill(template: str, rng: np.random.Generator, partner_name: str = "hey") -> str:
    """Fill a template's slots with random values (the partner slot with a name)."""
    def value(m: re.Match[str]) -> str:
        key = m.group(1)
        if key == "partner":
            return partner_name
        options = SLOTS[key]
        return options[int(rng.integers(len(options)))]

    return _SLOT.sub(value, template)


# A template is a question when it starts with one of these (or is a side question,
# said with a rising voice); a manual transcript ends it in '?'.
QUESTION_STARTS = frozenset(
    ["where", "what", "what's", "where's", "which", "how", "when", "who", "why", "is", "are",
     "do", "does", "did", "can", "could", "would", "will", "should", "shall", "may", "have",
     "wasn't", "didn't"])


def is_question(intent: str, template_words: list[str]) -> bool:
    return intent == "side_question" or template_words[0].lower() in QUESTION_STARTS


def phrase(intent: str, rng: np.random.Generator, *, partner_name: str = "hey",
           to_robot: bool = False, addressing_p: float = 0.0, hold: bool = False,
           hold_p: float = 0.0, disfluency_p: float = 0.0, question_mark: bool = False) -> str:
    """One utterance of ``intent``: a template, its slots, and the text cues it carries.
    ``question_mark`` ends a question in '?' (before a hold marker); it draws nothing
    from ``rng``, so the words are the same either way."""
    bank = BANKS[intent]
    words = fill(bank[int(rng.integers(len(bank)))], rng, partner_name).split()
    question = question_mark and is_question(intent, words)
    if rng.random() < addressing_p:
        bank_a = ADDRESSING_WORDS if to_robot else ADDRESSING_WORDS_OTHER
        words = bank_a[int(rng.integers(len(bank_a)))].split() + words
    if to_robot and rng.random() < 0.15:  # politeness variant
        words = words + [POLITE[int(rng.integers(len(POLITE)))]]
    if len(words) > 2 and rng.random() < disfluency_p:
        at = int(rng.integers(1, len(words)))
        if rng.random() < 0.3:  # a repetition rather than a filler
            words.insert(at, words[at - 1])
        else:
            words.insert(at, FILLERS[int(rng.integers(len(FILLERS)))])
    if question:
        words[-1] += "?"
    if hold and rng.random() < hold_p:
        words = words + HOLD_MARKERS[int(rng.integers(len(HOLD_MARKERS)))].split()
    return " ".join(words)
