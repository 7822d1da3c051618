use trackdrop_messages::{wire, ReleasePlan};

use super::*;

/// Walks one value of `format` in `body` from `at` the way a client holding only the schema
/// would; returns where it ends.
fn walk(schema: &Schema, format: &Format, body: &[u8], at: usize) -> usize {
    let u64_at = |at: usize| u64::from_le_bytes(body[at..at + 8].try_into().unwrap()) as usize;
    match format {
        Format::TypeName(name) => walk_container(schema, &schema.types[name], body, at),
        Format::Unit => at,
        Format::Bool | Format::U8 | Format::I8 => at + 1,
        Format::U16 | Format::I16 => at + 2,
        Format::U32 | Format::I32 | Format::F32 | Format::Char => at + 4,
        Format::U64 | Format::I64 | Format::F64 => at + 8,
        Format::U128 | Format::I128 => at + 16,
        Format::Str | Format::Bytes => at + 8 + u64_at(at),
        Format::Option(inner) => match body[at] {
            0 => at + 1,
            _ => walk(schema, inner, body, at + 1),
        },
        Format::Seq(inner) => (0..u64_at(at)).fold(at + 8, |at, _| walk(schema, inner, body, at)),
        Format::TupleArray { content, size } => {
            (0..*size).fold(at, |at, _| walk(schema, content, body, at))
        }
        Format::Tuple(items) => items.iter().fold(at, |at, f| walk(schema, f, body, at)),
        Format::Map { .. } | Format::Variable(_) => panic!("not in the messages: {format:?}"),
    }
}

fn walk_container(schema: &Schema, c: &ContainerFormat, body: &[u8], at: usize) -> usize {
    match c {
        ContainerFormat::Struct(fields) => fields
            .iter()
            .fold(at, |at, f| walk(schema, &f.value, body, at)),
        ContainerFormat::Enum(variants) => {
            let tag = u32::from_le_bytes(body[at..at + 4].try_into().unwrap());
            assert!(variants.contains_key(&tag), "tag {tag} not in {variants:?}");
            at + 4
        }
        ContainerFormat::NewTypeStruct(inner) => walk(schema, inner, body, at),
        ContainerFormat::TupleStruct(items) => {
            items.iter().fold(at, |at, f| walk(schema, f, body, at))
        }
        ContainerFormat::UnitStruct => at,
    }
}

struct EncodedDefault;

impl TopicVisitor for EncodedDefault {
    type Output = (String, Vec<u8>);
    fn visit<M: Message>(self, _: Topic<M>) -> Self::Output {
        let bytes = wire::encode(&M::default()).unwrap();
        (wire::schema_name(M::TYPE_NAME).to_owned(), bytes)
    }
}

#[test]
fn a_client_with_the_schema_alone_walks_every_topics_message_to_its_last_byte() {
    let schema = Schema::traced().unwrap();
    assert_eq!(schema.topics.len(), MESSAGE_TOPIC_NAMES.len());
    for topic in MESSAGE_TOPIC_NAMES {
        let (name, bytes) = visit_topic(topic, EncodedDefault).unwrap();
        assert_eq!(schema.topics[topic], name);
        let body = &bytes[wire::ENVELOPE_BYTES..];
        let end = walk(&schema, &Format::TypeName(name.clone()), body, 0);
        assert_eq!(end, body.len(), "{topic} ({name})");
    }
}

#[test]
fn an_enum_field_sits_where_the_schema_says_with_the_tag_the_schema_gives() {
    let schema = Schema::traced().unwrap();
    let ContainerFormat::Enum(reasons) = &schema.types["RefusalReason"] else {
        panic!("{:?}", schema.types["RefusalReason"]);
    };
    // Every value, variant 0 included, with its tag.
    let names: Vec<&str> = reasons.values().map(|v| v.name.as_str()).collect();
    assert_eq!(names[0], "None");
    assert!(names.contains(&"PilotOverride"), "{names:?}");
    let ContainerFormat::Struct(fields) = &schema.types["ReleasePlan"] else {
        panic!()
    };
    let plan = ReleasePlan {
        refusal: RefusalReason::PilotOverride,
        ..Default::default()
    };
    let bytes = wire::encode(&plan).unwrap();
    let body = &bytes[wire::ENVELOPE_BYTES..];
    let before = fields.iter().take_while(|f| f.name != "refusal");
    let at = before.fold(0, |at, f| walk(&schema, &f.value, body, at));
    let tag = u32::from_le_bytes(body[at..at + 4].try_into().unwrap());
    assert_eq!(reasons[&tag].name, "PilotOverride");
}

#[test]
fn the_sample_encoding_names_the_type_as_the_schema_does_and_its_version() {
    let schema = Schema::traced().unwrap();
    let encoding = wire::encoding_of::<ReleasePlan>();
    assert_eq!(
        encoding,
        format!("trackdrop/bincode;ReleasePlan;v{SCHEMA_VERSION}")
    );
    assert!(schema.types.contains_key("ReleasePlan"));
    assert_eq!(schema.encoding, encoding.split(';').next().unwrap());
}

#[test]
fn the_catalogue_holds_the_layouts_of_these_types() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/messages.md");
    let document = std::fs::read_to_string(path).unwrap();
    let schema = Schema::traced().unwrap();
    let current = markdown::rewrite(&document, &schema).expect("docs/messages.md has the markers");
    assert!(
        current == document,
        "docs/messages.md is not what the types say: run `trackdrop schema --docs docs/messages.md`"
    );
    assert!(document.contains("### `RefusalReason`"));
}

#[test]
fn the_schema_file_in_docs_is_what_the_vehicle_serves() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/schema.json");
    let file = std::fs::read_to_string(path).unwrap_or_default();
    assert!(
        file.trim_end() == Schema::traced().unwrap().to_json(),
        "docs/schema.json is not what the types say: run `trackdrop schema > docs/schema.json`"
    );
}

#[test]
fn a_json_schema_requires_every_field_and_types_each() {
    let schema = Schema::traced().unwrap();
    let tracks = json_schema::of_type(&schema, "Tracks", "trackdrop::Tracks").unwrap();
    let required: Vec<&str> = tracks["required"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(
        required,
        [
            "header",
            "primary_id",
            "has_primary",
            "tracks",
            "observations_taken"
        ]
    );
    assert_eq!(
        tracks["properties"]["tracks"]["items"]["$ref"],
        "#/$defs/Track"
    );
    let track = &tracks["$defs"]["Track"]["properties"];
    assert_eq!(track["position_ned_m"]["minItems"], 3);
    assert_eq!(track["id"]["maximum"], f64::from(u32::MAX));
    let status = &tracks["$defs"]["TrackStatus"]["anyOf"][0]["enum"];
    assert_eq!(status[0], "Tentative");
    assert!(json_schema::of_type(&schema, "NoSuchType", "x").is_none());
}
