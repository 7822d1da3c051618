//! JSON Schemas (draft 2020-12) of the JSON that serde writes for the messages, as the flight
//! log's channels hold them: a struct an object with every field required and no other, an
//! enum its variant's name, a fixed array its exact number of items, and a float a number or
//! `null` (serde_json writes NaN and the infinities as `null`).

use serde_json::{json, Map, Value};

use crate::{ContainerFormat, Format, Schema, VariantFormat};

/// The schema of type `name` (as `Schema::types` names it), with every type it uses under
/// `$defs`; `None` for a name the schema does not have.
pub fn of_type(schema: &Schema, name: &str, title: &str) -> Option<Value> {
    let root = schema.types.get(name)?;
    let defs: Map<String, Value> = schema
        .types
        .iter()
        .map(|(n, c)| (n.clone(), container(c)))
        .collect();
    let mut out = container(root);
    let object = out.as_object_mut()?;
    object.insert(
        "$schema".into(),
        json!("https://json-schema.org/draft/2020-12/schema"),
    );
    object.insert("title".into(), json!(title));
    object.insert("$defs".into(), Value::Object(defs));
    Some(out)
}

/// Every type's schema, rendered, by its name in the schema; each titled `trackdrop::<name>`,
/// as the message types' own names are.
pub fn all(schema: &Schema) -> std::collections::BTreeMap<String, String> {
    schema
        .types
        .keys()
        .filter_map(|name| {
            let value = of_type(schema, name, &format!("trackdrop::{name}"))?;
            Some((name.clone(), value.to_string()))
        })
        .collect()
}

fn container(c: &ContainerFormat) -> Value {
    match c {
        ContainerFormat::Struct(fields) => {
            let properties: Map<String, Value> = fields
                .iter()
                .map(|f| (f.name.clone(), format(&f.value)))
                .collect();
            let required: Vec<&str> = fields.iter().map(|f| f.name.as_str()).collect();
            json!({
                "type": "object",
                "properties": properties,
                "required": required,
                "additionalProperties": false,
            })
        }
        ContainerFormat::Enum(variants) => {
            // Unit variants are their names; a variant with data is `{name: data}`.
            let (units, others): (Vec<_>, Vec<_>) = variants
                .values()
                .partition(|v| matches!(v.value, VariantFormat::Unit));
            let names: Vec<&str> = units.iter().map(|v| v.name.as_str()).collect();
            let mut any_of = vec![json!({"type": "string", "enum": names})];
            any_of.extend(others.iter().map(|v| {
                json!({
                    "type": "object",
                    "properties": {v.name.clone(): variant(&v.value)},
                    "required": [v.name],
                    "additionalProperties": false,
                })
            }));
            json!({ "anyOf": any_of })
        }
        ContainerFormat::NewTypeStruct(inner) => format(inner),
        ContainerFormat::TupleStruct(items) => tuple(items),
        ContainerFormat::UnitStruct => json!({"type": "null"}),
    }
}

fn variant(v: &VariantFormat) -> Value {
    match v {
        VariantFormat::NewType(inner) => format(inner),
        VariantFormat::Tuple(items) => tuple(items),
        VariantFormat::Struct(fields) => container(&ContainerFormat::Struct(fields.clone())),
        VariantFormat::Unit | VariantFormat::Variable(_) => json!({"type": "null"}),
    }
}

fn tuple(items: &[Format]) -> Value {
    let items: Vec<Value> = items.iter().map(format).collect();
    json!({"type": "array", "prefixItems": items, "items": false})
}

fn integer(min: f64, max: f64) -> Value {
    json!({"type": "integer", "minimum": min, "maximum": max})
}

fn format(f: &Format) -> Value {
    match f {
        Format::TypeName(name) => json!({"$ref": format!("#/$defs/{name}")}),
        Format::Unit => json!({"type": "null"}),
        Format::Bool => json!({"type": "boolean"}),
        Format::I8 => integer(i8::MIN.into(), i8::MAX.into()),
        Format::I16 => integer(i16::MIN.into(), i16::MAX.into()),
        Format::I32 => integer(i32::MIN.into(), i32::MAX.into()),
        Format::U8 => integer(0.0, u8::MAX.into()),
        Format::U16 => integer(0.0, u16::MAX.into()),
        Format::U32 => integer(0.0, u32::MAX.into()),
        Format::I64 | Format::I128 => json!({"type": "integer"}),
        Format::U64 | Format::U128 => json!({"type": "integer", "minimum": 0}),
        Format::F32 | Format::F64 => json!({"type": ["number", "null"]}),
        Format::Char | Format::Str => json!({"type": "string"}),
        Format::Bytes => json!({"type": "array", "items": integer(0.0, 255.0)}),
        Format::Option(inner) => json!({"anyOf": [{"type": "null"}, format(inner)]}),
        Format::Seq(inner) => json!({"type": "array", "items": format(inner)}),
        Format::Map { value, .. } => {
            json!({"type": "object", "additionalProperties": format(value)})
        }
        Format::Tuple(items) => tuple(items),
        Format::TupleArray { content, size } => json!({
            "type": "array",
            "items": format(content),
            "minItems": size,
            "maxItems": size,
        }),
        Format::Variable(_) => json!({}),
    }
}
