"""The plan sets a samples.parquet row carries, as evaluation sources (every benchmark's rows
have these columns; a benchmark that ships no model plans leaves them empty)."""

# The plan sets the release ships, as evaluation sources.
# source name -> (samples column holding the plan, samples column of the reference gold plan)
SHIPPED_SOURCES = {
    "gold": ("gold_1", "gold_1"),
    "gold_2": ("gold_2", "gold_2"),
    "gpt4v": ("gpt4v_plan", "gold_1"),
    "gemini": ("gemini_plan", "gold_2"),
}
LABELS = {"gpt4v": "gpt4v_correct", "gemini": "gemini_correct"}
SOURCE_TITLES = {"gold": "Gold plan (style 1)", "gold_2": "Gold plan (style 2)",
                 "gpt4v": "GPT-4V (shipped)", "gemini": "Gemini-Pro-1.5 (shipped)"}
